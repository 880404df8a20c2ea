"""The Goal Generator: the paper's CVAE from (imagination, current frame, instruction) to the
goal the PolicyNet follows, in PyTorch. Names mirror `models/src/goal_generator.rs`.

The identity path gives the policy φ(imagined frame) (φ: the PolicyNet's own goal encoder).
An imagination is wrong in known ways (the view shifted the wrong way, a tree not yet chopped),
and φ of a wrong frame is a goal the policy goes wrong with. The Goal Generator reads φ of the
imagination, φ of the current frame and the instruction, and writes the goal map that the true
sub-goal would have given: it learns, from the Imaginator's own mistakes on training triplets,
what the imagination meant.

All inputs and the output are φ maps (``goal_channels`` × 9 × 9, flattened channel-major as in
the `Goal` payload), so the network stays on the tile grid, where the policy fuses the goal:

- ``text``: Linear(384 → ``text_channels``), broadcast over the grid;
- ``decoder.conv.{i}``: 3×3 convolutions (ReLU between) over [φ(imagination), φ(frame), text,
  z] → a correction added to φ(imagination) (the last layer starts at zero: the untrained
  generator is the identity path);
- ``encoder`` (training only, not exported): q(z | φ(true sub-goal), condition), a diagonal
  Gaussian over ``latent_dim``; at inference z = 0, the prior's mean, as in the text prior.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class GoalGeneratorConfig:
    goal_channels: int = 12
    grid: int = 9
    text_dim: int = 384
    text_channels: int = 32
    latent_dim: int = 16
    width: int = 64
    layers: int = 3

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def goal_dim(self) -> int:
        return self.goal_channels * self.grid * self.grid


class ConvStack(nn.Module):
    """3×3 convolutions, ReLU between them (not after the last)."""

    def __init__(self, channels: list[int]):
        super().__init__()
        self.conv = nn.ModuleList(nn.Conv2d(a, b, 3, padding=1) for a, b in zip(channels, channels[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, conv in enumerate(self.conv):
            x = conv(x)
            if i + 1 < len(self.conv):
                x = F.relu(x)
        return x


class Encoder(nn.Module):
    def __init__(self, cfg: GoalGeneratorConfig):
        super().__init__()
        self.conv = ConvStack([3 * cfg.goal_channels + cfg.text_channels, cfg.width, cfg.width])
        self.out = nn.Linear(cfg.width, 2 * cfg.latent_dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = F.relu(self.conv(x)).mean((2, 3))
        mu, logvar = self.out(h).chunk(2, dim=1)
        return mu, logvar


class GoalGenerator(nn.Module):
    EXPORTED = ("text.", "decoder.")

    def __init__(self, cfg: GoalGeneratorConfig = GoalGeneratorConfig()):
        super().__init__()
        self.cfg = cfg
        self.text = nn.Linear(cfg.text_dim, cfg.text_channels)
        c_in = 2 * cfg.goal_channels + cfg.text_channels + cfg.latent_dim
        self.decoder = ConvStack([c_in] + [cfg.width] * (cfg.layers - 1) + [cfg.goal_channels])
        nn.init.zeros_(self.decoder.conv[-1].weight)
        nn.init.zeros_(self.decoder.conv[-1].bias)
        self.encoder = Encoder(cfg)

    def _map(self, flat: torch.Tensor) -> torch.Tensor:
        c = self.cfg
        return flat.view(flat.shape[0], c.goal_channels, c.grid, c.grid)

    def _broadcast(self, v: torch.Tensor) -> torch.Tensor:
        return v[:, :, None, None].expand(-1, -1, self.cfg.grid, self.cfg.grid)

    def condition(self, imagined: torch.Tensor, frame: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        """[B, 2·goal_channels + text_channels, 9, 9] from flat φ maps and sentence embeddings."""
        return torch.cat([self._map(imagined), self._map(frame), self._broadcast(self.text(text))], dim=1)

    def decode(self, imagined: torch.Tensor, frame: torch.Tensor, text: torch.Tensor,
               z: torch.Tensor | None = None) -> torch.Tensor:
        """The goal [B, goal_dim] for φ(imagination), φ(current frame) and the instruction's
        embedding; z = 0 (the prior's mean) unless given."""
        if z is None:
            z = torch.zeros(imagined.shape[0], self.cfg.latent_dim)
        x = torch.cat([self.condition(imagined, frame, text), self._broadcast(z)], dim=1)
        return imagined + self.decoder(x).flatten(1)

    def forward(self, imagined: torch.Tensor, frame: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        return self.decode(imagined, frame, text)

    def posterior(self, imagined, frame, text, target) -> tuple[torch.Tensor, torch.Tensor]:
        return self.encoder(torch.cat([self._map(target), self.condition(imagined, frame, text)], dim=1))

    def exported_state(self) -> dict[str, torch.Tensor]:
        """What inference needs (the decoder side), as `models/src/goal_generator.rs` loads it."""
        return {k: v for k, v in self.state_dict().items() if k.startswith(self.EXPORTED)}
