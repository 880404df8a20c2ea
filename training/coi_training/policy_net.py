"""PolicyNet π(action | frame, goal embedding) and its goal encoder φ, in PyTorch.

The module and parameter names are the Rust model's (`models/src/policy_net.rs`): a
checkpoint exported with `export_safetensors` loads there as is.

- ``frame_encoder``: 4 strided 4×4 convolutions (64→32→16→8→4 px) + a linear projection.
- ``goal_encoder`` (φ): the same shape over the goal frame alone → the goal embedding
  (``goal_dim`` = 512), as STEVE-1 embeds its visual goal. A goal producer computes it once
  per imagination and the policy uses it for every frame until the next: the embedding must
  not depend on the frame being acted on. An imagined frame goes through the same φ.
- ``head``: MLP over [frame features, goal embedding] → 17 action logits. A zero goal
  embedding means "no goal": training drops goals to zero for a share of samples, so the same
  network is the unconditional policy and supports classifier-free guidance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

NUM_ACTIONS = 17


@dataclass(frozen=True)
class PolicyNetConfig:
    width: int = 32
    frame_dim: int = 256
    goal_dim: int = 512
    hidden: int = 256

    def to_dict(self) -> dict:
        return asdict(self)


class ConvEncoder(nn.Module):
    def __init__(self, in_channels: int, width: int, out_dim: int):
        super().__init__()
        chans = [in_channels, width, 2 * width, 4 * width, 4 * width]
        self.conv = nn.ModuleList(nn.Conv2d(chans[i], chans[i + 1], 4, stride=2, padding=1) for i in range(4))
        self.proj = nn.Linear(4 * width * 4 * 4, out_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv in self.conv:
            x = F.relu(conv(x))
        return self.proj(x.flatten(1))


class Head(nn.Module):
    def __init__(self, in_dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden)
        self.fc2 = nn.Linear(hidden, NUM_ACTIONS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.relu(self.fc1(x)))


def to_input(frames_u8: torch.Tensor) -> torch.Tensor:
    """uint8 [B, 64, 64, 3] (as recorded) → float [B, 3, 64, 64] in [0, 1]."""
    return frames_u8.permute(0, 3, 1, 2).float() / 255.0


class PolicyNet(nn.Module):
    def __init__(self, cfg: PolicyNetConfig = PolicyNetConfig()):
        super().__init__()
        self.cfg = cfg
        self.frame_encoder = ConvEncoder(3, cfg.width, cfg.frame_dim)
        self.goal_encoder = ConvEncoder(3, cfg.width, cfg.goal_dim)
        self.head = Head(cfg.frame_dim + cfg.goal_dim, cfg.hidden)

    def embed_goal(self, goal_u8: torch.Tensor) -> torch.Tensor:
        """φ(goal frame) → [B, goal_dim]."""
        return self.goal_encoder(to_input(goal_u8))

    def forward(self, obs_u8: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Action logits [B, 17] for frames and goal embeddings (zeros: no goal)."""
        features = self.frame_encoder(to_input(obs_u8))
        return self.head(torch.cat([features, goal], dim=1))


def guided_logits(net: PolicyNet, obs_u8: torch.Tensor, goal: torch.Tensor, scale: float) -> torch.Tensor:
    """Classifier-free guidance: uncond + scale · (cond − uncond); scale 1 is the plain policy.
    The frame is encoded once and only the head runs twice, as in `models/src/policy_net.rs`."""
    features = net.frame_encoder(to_input(obs_u8))
    cond = net.head(torch.cat([features, goal], dim=1))
    if scale == 1.0:
        return cond
    uncond = net.head(torch.cat([features, torch.zeros_like(goal)], dim=1))
    return uncond + scale * (cond - uncond)
