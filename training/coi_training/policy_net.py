"""PolicyNet π(action | frame, goal map) and its goal encoder φ, in PyTorch.

The goal is *spatial*: φ(goal frame) is a C×H×W map, flattened to ``goal_dim`` floats for the
`Goal` payload, and the policy concatenates it with the frame's feature map at the same
resolution, so "where is that place relative to me" is computed while both images still have
space (early fusion). φ does not see the frame being acted on: a goal producer computes it once
per imagination and the policy uses it for every frame until the next. A zero map means "no
goal": training drops goals to zero for a share of samples, so the same network is the
unconditional policy and supports classifier-free guidance.

Two fusion designs (``PolicyNetConfig.fusion``), compared on the validation split
(`models/weights/policy_net.md`):

- ``tile`` (the one the Rust model implements, `models/src/policy_net.rs`, name for name):
  Crafter draws a frame as a 9×9 grid of 7-px tiles, so a 7×7 stride-7 convolution turns each
  tile into one feature vector. ``frame_encoder`` / ``goal_encoder``: ``patch`` (7×7/7) →
  ReLU → ``mix`` (1×1) → 9×9 maps (the goal's: ``goal_channels`` × 9 × 9, linear). ``trunk``:
  three 3×3 convolutions over the concatenated maps (the last with stride 2: 9×9 → 5×5), then
  ``head`` fc1 → ReLU → fc2 → 17 logits.
- ``stride16``: the previous PolicyNet's 4×4 stride-2 convolutions, split at 16×16: two for
  the frame and two for the goal (``goal_channels`` × 16 × 16), two more after the fusion,
  then the same head.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .tiles import GRID, TILE  # 63 px = 9 tiles of 7 px; row and column 63 are black

NUM_ACTIONS = 17


@dataclass(frozen=True)
class PolicyNetConfig:
    fusion: str = "tile"
    width: int = 64  # frame feature channels
    goal_channels: int = 12  # channels of the goal map
    trunk: int = 128  # channels after the fusion
    hidden: int = 256  # head
    history: int = 0  # earlier frames stacked after the current one, channel-wise (0: none)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def grid(self) -> int:
        return GRID if self.fusion == "tile" else 16

    @property
    def frame_channels(self) -> int:
        return 3 * (1 + self.history)

    @property
    def goal_dim(self) -> int:
        return self.goal_channels * self.grid * self.grid


class TileEncoder(nn.Module):
    """Frame → [B, out, 9, 9]: one feature vector per 7-px tile."""

    def __init__(self, width: int, out: int, relu_out: bool, channels: int = 3):
        super().__init__()
        self.patch = nn.Conv2d(channels, width, TILE, stride=TILE)
        self.mix = nn.Conv2d(width, out, 1)
        self.relu_out = relu_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.mix(F.relu(self.patch(x[:, :, : GRID * TILE, : GRID * TILE])))
        return F.relu(x) if self.relu_out else x


class StrideEncoder(nn.Module):
    """Frame → [B, out, 16, 16] with two 4×4 stride-2 convolutions."""

    def __init__(self, width: int, out: int, relu_out: bool, channels: int = 3):
        super().__init__()
        self.conv = nn.ModuleList([nn.Conv2d(channels, width, 4, stride=2, padding=1), nn.Conv2d(width, out, 4, stride=2, padding=1)])
        self.relu_out = relu_out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv[1](F.relu(self.conv[0](x)))
        return F.relu(x) if self.relu_out else x


class Trunk(nn.Module):
    """Fused maps → flat features."""

    def __init__(self, cfg: PolicyNetConfig):
        super().__init__()
        c_in = cfg.width + cfg.goal_channels
        if cfg.fusion == "tile":
            specs = [(c_in, 3, 1, 1), (cfg.trunk, 3, 1, 1), (cfg.trunk, 3, 2, 1)]  # 9 → 9 → 9 → 5
            self.out_dim = cfg.trunk * 5 * 5
        else:
            specs = [(c_in, 4, 2, 1), (cfg.trunk, 4, 2, 1)]  # 16 → 8 → 4
            self.out_dim = cfg.trunk * 4 * 4
        self.conv = nn.ModuleList(nn.Conv2d(c, cfg.trunk, k, stride=s, padding=p) for c, k, s, p in specs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv in self.conv:
            x = F.relu(conv(x))
        return x.flatten(1)


class Head(nn.Module):
    def __init__(self, in_dim: int, hidden: int):
        super().__init__()
        self.fc1 = nn.Linear(in_dim, hidden)
        self.fc2 = nn.Linear(hidden, NUM_ACTIONS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.relu(self.fc1(x)))


def to_input(frames_u8: torch.Tensor) -> torch.Tensor:
    """uint8 [B, 64, 64, C] (as recorded; C = 3 per stacked frame) → float [B, C, 64, 64] in [0, 1]."""
    return frames_u8.permute(0, 3, 1, 2).float() / 255.0


class PolicyNet(nn.Module):
    def __init__(self, cfg: PolicyNetConfig = PolicyNetConfig()):
        super().__init__()
        if cfg.fusion not in ("tile", "stride16"):
            raise ValueError(f"unknown fusion {cfg.fusion!r}")
        self.cfg = cfg
        encoder = TileEncoder if cfg.fusion == "tile" else StrideEncoder
        self.frame_encoder = encoder(cfg.width, cfg.width, relu_out=True, channels=cfg.frame_channels)
        self.goal_encoder = encoder(cfg.width if cfg.fusion == "tile" else 32, cfg.goal_channels, relu_out=False)
        self.trunk = Trunk(cfg)
        self.head = Head(self.trunk.out_dim, cfg.hidden)

    def embed_goal(self, goal_u8: torch.Tensor) -> torch.Tensor:
        """φ(goal frame) → [B, goal_dim] (the C×H×W map, flattened channel-major)."""
        return self.goal_encoder(to_input(goal_u8)).flatten(1)

    def encode_frame(self, obs_u8: torch.Tensor) -> torch.Tensor:
        """uint8 [B, 64, 64, frame_channels]: the current frame, then ``history`` earlier ones."""
        return self.frame_encoder(to_input(obs_u8))

    def act(self, features: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Logits from frame feature maps and flat goal maps."""
        g = goal.view(goal.shape[0], self.cfg.goal_channels, self.cfg.grid, self.cfg.grid)
        return self.head(self.trunk(torch.cat([features, g], dim=1)))

    def forward(self, obs_u8: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Action logits [B, 17] for frames and goal maps (zeros: no goal)."""
        return self.act(self.encode_frame(obs_u8), goal)


def guided_logits(net: PolicyNet, obs_u8: torch.Tensor, goal: torch.Tensor, scale: float) -> torch.Tensor:
    """Classifier-free guidance: uncond + scale · (cond − uncond); scale 1 is the plain policy.
    The frame is encoded once; the fused trunk runs for both, as in `models/src/policy_net.rs`."""
    features = net.encode_frame(obs_u8)
    if scale == 1.0:
        return net.act(features, goal)
    both = net.act(torch.cat([features, features]), torch.cat([goal, torch.zeros_like(goal)]))
    cond, uncond = both.chunk(2)
    return uncond + scale * (cond - uncond)
