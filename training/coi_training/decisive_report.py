"""How many play rows ``--decisive-weight`` labels, by action and by who took it.

    python -m coi_training.decisive_report --rows 100000

A row is decisive when its action made the non-vital inventory change its goal frame shows
(``train_policy.decisive_steps``); counted over a random sample of one epoch's hindsight pairs.
"""

from __future__ import annotations

import argparse
import collections

import crafter.constants
import numpy as np
import torch

from .data import PlayData, default_play_root
from .train_policy import decisive_steps

# Action names in Crafter's own order (the indices every recording stores).
ACTIONS = crafter.constants.actions


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--rows", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    data = PlayData(args.data)
    # The trainer's defaults: gaps 2-20, 10% of goals dropped.
    pairs = data.hindsight("train", gap_min=2, gap_max=20, drop_goal=0.1, seed=0, epoch=0)
    rng = np.random.default_rng(args.seed)
    rows = np.sort(rng.choice(len(pairs["step"]), min(args.rows, len(pairs["step"])), replace=False))
    counts, seen = collections.Counter(), 0
    for chunk in np.array_split(rows, max(len(rows) // 2000, 1)):
        obs, goal, action, has_goal, expert = data.hindsight_batch("train", pairs, chunk)
        after = data.next_frames("train", pairs, chunk)
        decisive = decisive_steps(torch.from_numpy(obs), torch.from_numpy(after), torch.from_numpy(goal)).numpy()
        decisive &= has_goal & (action >= 0)
        seen += len(action)
        counts.update((int(a), bool(e)) for a, e in zip(action[decisive], expert[decisive]))
    print(f"{seen:,} rows, {sum(counts.values()):,} decisive "
          f"({sum(c for (_, e), c in counts.items() if not e):,} of them perturbed steps)")
    print(f"{'action':>20} {'expert':>8} {'perturbed':>10}")
    for a in sorted({a for a, _ in counts}):
        print(f"{ACTIONS[a]:>20} {counts[(a, True)]:>8} {counts[(a, False)]:>10}")


if __name__ == "__main__":
    main()
