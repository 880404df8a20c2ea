"""Builds the Multi-Modal Memory baseline (the paper's Appendix): Goal Drift triplets of the
train split, each with an instruction (a random train phrasing of its event), the φ embedding
of its current observation (for matching the frame) and of its sub-goal (the goal it gives).

    python -m coi_training.build_memory --weights models/weights

Retrieval (Rust, `imaginator-proc`'s `memory` producer): the stored phrasing closest to the
instruction in MiniLM space, then among its entries the observation closest to φ(current
frame); its sub-goal embedding is the goal.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

from .data import default_play_root
from .goals import embed_frames, goal_inputs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--weights", default="models/weights")
    ap.add_argument("--per-event", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(2)
    started = time.perf_counter()
    folder = Path(args.weights)
    data, net, cache = goal_inputs(args.data, folder)
    rng = np.random.default_rng(args.seed)
    t = data.triplets("goal_drift", "train")
    frames = data.frames("train")
    keep = frames.has(t["episode"])
    t = {k: v[keep] for k, v in t.items()}
    picked, phrasing = [], []
    for target in data.report["targets"]:
        kind = data.event_names.index(target)
        rows = np.flatnonzero(t["event"] == kind)
        rows = rng.choice(rows, size=min(args.per_event, len(rows)), replace=False)
        picked.append(rows)
        phrasing.append(rng.choice(cache.train_rows(target), size=len(rows)))
    rows, phrasing = np.concatenate(picked), np.concatenate(phrasing)
    obs = embed_frames(net, frames.frames[frames.rows(t["episode"][rows], t["obs"][rows])])
    goal = embed_frames(net, frames.frames[frames.rows(t["episode"][rows], t["goal"][rows])])
    used = np.unique(phrasing)
    index_of = {int(p): i for i, p in enumerate(used)}
    save_file({
        "text": cache.embeddings[used].contiguous(),
        "entry_text": torch.tensor([index_of[int(p)] for p in phrasing], dtype=torch.int64),
        "obs": obs.half().contiguous(),
        "goal": goal.half().contiguous(),
    }, str(folder / "memory.safetensors"))
    wall = time.perf_counter() - started
    meta = {"entries": int(len(rows)), "per_event": args.per_event, "texts": [cache.rows[int(p)]["text"] for p in used],
            "wall_s": round(wall, 1)}
    (folder / "memory.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"build_memory: {len(rows)} entries, {len(used)} phrasings in {wall:.0f} s")


if __name__ == "__main__":
    main()
