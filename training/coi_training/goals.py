"""Shared pieces of the goal baselines: the trained PolicyNet's φ and the instruction cache."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from .policy_net import PolicyNet, PolicyNetConfig


def load_policy_net(weights: Path) -> PolicyNet:
    card = json.loads(weights.with_suffix(".json").read_text())
    fields = PolicyNetConfig.__dataclass_fields__
    net = PolicyNet(PolicyNetConfig(**{k: v for k, v in card["config"].items() if k in fields}))
    net.load_state_dict({k: v.float() for k, v in load_file(str(weights)).items()})
    net.eval()
    return net


@torch.no_grad()
def embed_frames(net: PolicyNet, frames: np.ndarray, batch: int = 512) -> torch.Tensor:
    """φ of uint8 frames [N, 64, 64, 3] → [N, goal_dim]."""
    out = [net.embed_goal(torch.from_numpy(np.ascontiguousarray(frames[i : i + batch])))
           for i in range(0, len(frames), batch)]
    return torch.cat(out) if out else torch.zeros(0, net.cfg.goal_dim)


def goal_inputs(data_root: str, weights: Path):
    """What every goal baseline is built from: the dataset, the trained PolicyNet (its φ)
    and the instruction embeddings."""
    from .data import PlayData

    return PlayData(data_root), load_policy_net(weights / "policy_net.safetensors"), InstructionCache(weights)


class InstructionCache:
    """The MiniLM embeddings of every phrasing (``instruction_embeddings.*``)."""

    def __init__(self, folder: Path):
        self.rows = json.loads((folder / "instruction_embeddings.json").read_text())
        self.embeddings = load_file(str(folder / "instruction_embeddings.safetensors"))["embeddings"]

    def train_rows(self, event: str) -> list[int]:
        return [i for i, r in enumerate(self.rows) if r["event"] == event and not r["held_out"]]
