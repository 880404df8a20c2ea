"""How much probability PolicyNets give to stepping onto lava, on the states beside lava of
recorded rollouts (``coi dagger`` folders: the semantic map tells which moves would kill), or
of a split of the play data (each state with its hindsight goal, as the trainer validates):

    python -m coi_training.lava_report --weights models/weights OTHER_WEIGHTS --rollouts DIR...
    python -m coi_training.lava_report --weights models/weights OTHER_WEIGHTS --play validation

Prints, as JSON per network: the states beside lava, the mean probability of a move onto lava
there (with each state's oracle goal, guidance 1), the share of those states where such a
move is the most likely action, and what the mean implies: lava steps per 1000 such states.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from .dagger import DaggerData
from .data import PlayData, default_play_root
from .goals import load_policy_net
from .train_policy import lava_mass, student_logits


def rollout_states(roots: list[str]):
    """Batches (obs, goal, has goal, lava moves) of every rollout state beside lava."""
    data = DaggerData(roots)
    rows = np.flatnonzero(data.lava_moves.any(1))
    for at in range(0, len(rows), 256):
        part = rows[at : at + 256]
        obs, goal, _, has_goal, _ = data.batch(part, np.random.default_rng(0), drop_goal=0.0)
        yield obs, goal, has_goal, data.lava_moves[part]


def play_states(root: str, split: str):
    """The same for a split of the play data, with the trainer's validation goals."""
    data = PlayData(root)
    pairs = data.hindsight(split, gap_min=2, gap_max=20, drop_goal=0.0, seed=0, epoch=0)
    rows = np.flatnonzero(data.lava_batch(split, pairs, np.arange(len(pairs["step"]))).any(1))
    for at in range(0, len(rows), 256):
        part = rows[at : at + 256]
        obs, goal, _, has_goal, _ = data.hindsight_batch(split, pairs, part)
        yield obs, goal, has_goal, data.lava_batch(split, pairs, part)


@torch.no_grad()
def report(weights: Path, batches: list) -> dict:
    net = load_policy_net(weights / "policy_net.safetensors").eval()
    masses, argmax_lava, n = [], 0, 0
    for obs, goal, has_goal, lava in batches:
        lava = torch.from_numpy(lava)
        n += len(lava)
        logits = student_logits(net, torch.from_numpy(obs), torch.from_numpy(goal), torch.from_numpy(has_goal))
        masses.append(lava_mass(logits, lava).numpy())
        argmax_lava += int(lava.gather(1, logits.argmax(1, keepdim=True)).sum())
    mass = np.concatenate(masses) if masses else np.zeros(0)
    return {"weights": str(weights), "states_beside_lava": n,
            "mean_lava_probability": float(mass.mean()) if len(mass) else None,
            "argmax_onto_lava_share": argmax_lava / max(n, 1),
            "lava_steps_per_1000_states": 1000 * float(mass.mean()) if len(mass) else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--weights", nargs="+", type=Path, required=True, help="weights folders (policy_net.safetensors)")
    source = ap.add_mutually_exclusive_group(required=True)
    source.add_argument("--rollouts", nargs="+", help="`coi dagger` output folders")
    source.add_argument("--play", metavar="SPLIT", help="a split of the play data")
    ap.add_argument("--data", default=default_play_root())
    args = ap.parse_args()
    torch.set_num_threads(2)
    batches = list(rollout_states(args.rollouts) if args.rollouts else play_states(args.data, args.play))
    print(json.dumps([report(w, batches) for w in args.weights], indent=2))


if __name__ == "__main__":
    main()
