"""When do Goal Drift events happen, and can a frame tell? Prints, for one split:

    python -m coi_training.event_timing [--split validation]

- per drift and per event, the share of triplets cut while the expert followed the triplet's
  instruction (``instructed``), and how often the instructed item's count changes in each part;
- a privileged rule on the recorded semantic map (the whole 64×64 world around the player, which
  no frame shows): "the event happens within k" iff the shortest walk to a tile next to the
  nearest target material is at most k steps; its AUC says whether geometry decides the timing.
"""

from __future__ import annotations

import argparse
from collections import deque

import numpy as np

from .data import PlayData, default_play_root, load_episode_arrays
from .imagination_data import EVENT_ITEM, load_triplets
from .semantic import CENTRE
from .tiles import ITEMS

# Crafter's semantic ids (engine.SemanticView: materials in constants order, then objects).
TARGETS = {"collect_drink": {1}, "collect_wood": {6}, "collect_stone": {3}, "collect_sapling": {2},
           "eat_cow": {14}}
WALKABLE = {2, 4, 5}  # grass, path, sand


def walk_to_target(sem: np.ndarray, targets: set[int]) -> int:
    """Steps to stand next to the nearest target and act on it (99: none reachable)."""
    seen = np.zeros(sem.shape, bool)
    seen[CENTRE, CENTRE] = True
    queue = deque([(CENTRE, CENTRE, 0)])
    while queue:
        x, y, d = queue.popleft()
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = x + dx, y + dy
            if 0 <= a < sem.shape[0] and 0 <= b < sem.shape[1] and not seen[a, b]:
                if sem[a, b] in targets:
                    return d + 1
                seen[a, b] = True
                if sem[a, b] in WALKABLE:
                    queue.append((a, b, d + 1))
    return 99


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """Mann-Whitney AUC, ties split evenly."""
    order = np.argsort(score, kind="stable")
    ranks = np.empty(len(score))
    ranks[order] = np.arange(1, len(score) + 1)
    for v in np.unique(score):  # average ranks of ties
        m = score == v
        ranks[m] = ranks[m].mean()
    pos = label == 1
    return float((ranks[pos].sum() - pos.sum() * (pos.sum() + 1) / 2) / (pos.sum() * (~pos).sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--split", default="validation")
    args = ap.parse_args()
    data = PlayData(args.data)
    t = load_triplets(data, args.split)
    names = np.array(data.event_names)[t.event]
    has_item = np.array([n in EVENT_ITEM for n in names])
    rows = np.arange(len(t))
    item = np.array([ITEMS.index(EVENT_ITEM[n]) if n in EVENT_ITEM else 0 for n in names])
    changed = t.goal_inventory[rows, item] != t.cur_inventory[rows, item]
    print(f"{args.split}: {has_item.sum():,} triplets of item events; instructed {t.instructed[has_item].mean():.3f}")
    for label, groups in (("drift", t.drift), ("event", names)):
        for g in np.unique(groups[has_item]):
            m = has_item & (groups == g)
            ins, other = m & t.instructed, m & ~t.instructed
            print(f"  {label} {g}: {m.sum():,} triplets, instructed {t.instructed[m].mean():.3f}; count changes "
                  f"{changed[ins].mean():.3f} where instructed, {changed[other].mean():.3f} where not")
    score, label = [], []
    for ep in np.unique(t.episode):
        picked = np.flatnonzero((t.episode == ep) & np.isin(names, list(TARGETS)))
        if not len(picked):
            continue
        sem = load_episode_arrays(data.root / data.episode_list[ep].path, ("semantic",))["semantic"]
        for r in picked:
            score.append(t.k[r] - walk_to_target(sem[t.obs_step[r]], TARGETS[names[r]]))
            label.append(int(changed[r]))
    score_a, label_a = np.array(score, float), np.array(label)
    print(f"privileged walk-length rule on {len(label_a):,} collect / eat triplets: AUC {auc(score_a, label_a):.3f}")
    for th in (-2, 0, 2):
        pred = score_a >= th
        print(f"  k - walk >= {th}: changed {pred[label_a == 1].mean():.3f}, unchanged {(~pred)[label_a == 0].mean():.3f}")


if __name__ == "__main__":
    main()
