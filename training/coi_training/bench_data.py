"""How fast the Python reader feeds training: ``python -m coi_training.bench_data``.

Prints the time to open the index, to build the split's frame cache (first use only), to draw
one epoch of hindsight pairs, and batches/s and frames/s for random hindsight and triplet
batches. Asserts nothing.
"""

from __future__ import annotations

import argparse
import shutil
import time

import numpy as np

from .data import PlayData, default_play_root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--split", default="train")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--batches", type=int, default=200)
    ap.add_argument("--rebuild", action="store_true", help="drop the frame cache first")
    args = ap.parse_args()

    if args.rebuild:
        shutil.rmtree(f"{args.data}/cache", ignore_errors=True)
    t0 = time.perf_counter()
    data = PlayData(args.data)
    t1 = time.perf_counter()
    cache = data.frames(args.split)
    t2 = time.perf_counter()
    pairs = data.hindsight(args.split, epoch=0)
    t3 = time.perf_counter()
    n = len(pairs["step"])
    print(f"index open        {t1 - t0:8.2f} s  ({len(data.episode_list)} episodes)")
    print(f"frame cache       {t2 - t1:8.2f} s  ({cache.frames.shape[0]} frames of {args.split}, "
          f"{cache.frames.nbytes / 1e9:.2f} GB)")
    print(f"hindsight epoch   {t3 - t2:8.2f} s  ({n} pairs)")

    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for _ in range(args.batches):
        rows = rng.integers(0, n, size=args.batch)
        obs, goal, action, has_goal, expert = data.hindsight_batch(args.split, pairs, rows)
    dt = time.perf_counter() - t
    print(f"hindsight batches {args.batches / dt:8.1f} /s of {args.batch}  "
          f"({2 * args.batches * args.batch / dt:,.0f} frames/s)")

    trip = data.triplets("goal_drift", args.split)
    m = len(trip["episode"])
    t = time.perf_counter()
    for _ in range(args.batches):
        rows = rng.integers(0, m, size=args.batch)
        obs, goal, texts, k = data.triplet_batch(args.split, trip, rows, rng)
    dt = time.perf_counter() - t
    print(f"triplet batches   {args.batches / dt:8.1f} /s of {args.batch}  "
          f"({2 * args.batches * args.batch / dt:,.0f} frames/s; {m} goal_drift triplets)")


if __name__ == "__main__":
    main()
