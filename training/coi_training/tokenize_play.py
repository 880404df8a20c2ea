"""Grows the tile codebook over play frames and tokenizes every split.

    python -m coi_training.tokenize_play [--data $COI_CACHE/play] [--out models/weights/tiles.safetensors]
    python -m coi_training.tokenize_play --codebook models/weights/tiles.safetensors --out <scratch>

With ``--codebook`` the committed tokenizer (codes and inventory tables) is used as it is instead
of growing one: the token caches then speak the committed models' codes even where the play
data is not the data the codebook was grown on.

Writes the tokenizer (``tiles.safetensors`` + ``tiles.json``: codebook size, reconstruction error
on day and night frames, how often the lighting estimate from the player's tile is right) and,
per split, ``<data>/cache/<split>-tiles.npz``: tokens [N, 81], lighting level index, sleeping,
player position and inventory, row-aligned with the split's frame cache.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .data import SPLITS, PlayData, default_play_root, display_path, load_episode_arrays
from .tiles import Tokenizer, daylight_levels, grow, inventory_tables

COLUMNS = ("player_pos", "inventory", "daylight", "sleeping")
CHUNK = 4096


def split_columns(data: PlayData, split: str) -> dict[str, np.ndarray]:
    """The per-frame state columns of a split, aligned with its frame cache rows."""
    cache = data.frames(split)
    n = cache.frames.shape[0]
    out = {"player_pos": np.zeros((n, 2), np.int32), "inventory": np.zeros((n, 16), np.uint8),
           "daylight": np.ones(n, np.float32), "sleeping": np.zeros(n, np.uint8)}
    for e in data.episodes(split):
        at = cache.offset[e.index]
        if at < 0:
            continue
        cols = load_episode_arrays(data.root / e.path, COLUMNS)
        for k in COLUMNS:
            out[k][at : at + e.steps] = cols[k]
    return out


def level_index(daylight: np.ndarray) -> np.ndarray:
    levels = daylight_levels()
    return np.abs(daylight[:, None] - levels[None]).argmin(1).astype(np.int16)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", default=default_play_root())
    p.add_argument("--out", default=str(Path(__file__).resolve().parents[2] / "models/weights/tiles.safetensors"))
    p.add_argument("--threshold", type=float, default=4.0, help="mean squared distance (0–255) for a new code")
    p.add_argument("--codebook", help="tokenize with this tokenizer instead of growing one")
    args = p.parse_args()
    data = PlayData(args.data)
    levels = daylight_levels()
    cols = {s: split_columns(data, s) for s in SPLITS}

    train = data.frames("train").frames
    unlit = np.flatnonzero((cols["train"]["daylight"] == 1.0) & (cols["train"]["sleeping"] == 0))
    print(f"growing the codebook over {len(unlit):,} unlit train frames", file=sys.stderr)
    if args.codebook:
        tok = Tokenizer.load(Path(args.codebook))
        report: dict = {"codes": tok.size, "player_codes": len(tok.player), "threshold": tok.threshold,
                        "codebook": display_path(args.codebook), "reconstruction": {}, "lighting_estimate": {}}
        print(f"tokenizing with {display_path(args.codebook)} ({tok.size} codes)", file=sys.stderr)
    else:
        codes, player = grow((np.asarray(train[unlit[i : i + CHUNK]]) for i in range(0, len(unlit), CHUNK)),
                             args.threshold)
        empty_tables = (np.zeros((18, len(codes)), np.int8), np.zeros((18, 10), np.int32))
        tok = Tokenizer(codes, np.array(sorted(player), np.int32), *empty_tables, args.threshold)
        print(f"{tok.size} codes, {len(player)} seen on the player's tile", file=sys.stderr)
        report = {"codes": tok.size, "player_codes": len(player), "threshold": args.threshold,
                  "grown_over": {"split": "train", "frames": int(len(unlit)), "data": display_path(args.data)},
                  "reconstruction": {}, "lighting_estimate": {}}
    tokens = {}
    for split in SPLITS:
        frames, c = data.frames(split).frames, cols[split]
        lvl = level_index(c["daylight"])
        modes = [(float(levels[i]), bool(s)) for i, s in zip(lvl, c["sleeping"])]
        out = np.empty((len(frames), 81), np.int32)
        err = np.empty(len(frames), np.float32)
        for i in range(0, len(frames), CHUNK):
            f = np.asarray(frames[i : i + CHUNK])
            m = modes[i : i + CHUNK]
            out[i : i + CHUNK] = tok.encode(f, m)
            rec = np.empty_like(f)
            for mode in set(m):
                rows = [j for j, mj in enumerate(m) if mj == mode]
                rec[rows] = tok.decode(out[i + np.array(rows)], mode)
            diff = (rec[:, :63, :63].astype(np.float32) - f[:, :63, :63]) / 255.0
            err[i : i + CHUNK] = (diff * diff).mean((1, 2, 3))
            print(f"\r{split}: {min(i + CHUNK, len(frames)):,}/{len(frames):,} frames", end="", file=sys.stderr)
        print(file=sys.stderr)
        tokens[split] = out
        night = c["daylight"] < 0.5
        day = ~night & (c["sleeping"] == 0)
        report["reconstruction"][split] = {
            "day_frames": int(day.sum()), "day_mse": float(err[day].mean()) if day.any() else None,
            "day_exact": float((err[day] == 0).mean()) if day.any() else None,
            "night_frames": int(night.sum()), "night_mse": float(err[night].mean()) if night.any() else None,
            "sleeping_frames": int((c["sleeping"] == 1).sum()),
            "sleeping_mse": float(err[c["sleeping"] == 1].mean()) if (c["sleeping"] == 1).any() else None,
        }
        print(split, report["reconstruction"][split], file=sys.stderr)

    if not args.codebook:
        tok.slot_count, tok.slot_code = inventory_tables(tokens["train"], cols["train"]["inventory"], tok.size)
    for split in SPLITS:
        read = tok.read_inventory(tokens[split])
        report.setdefault("inventory_read_exact", {})[split] = float(
            (read == np.minimum(cols[split]["inventory"], 9)).all(1).mean())

    rng = np.random.default_rng(0)
    val = data.frames("validation").frames
    c = cols["validation"]
    for name, rows in (("day", np.flatnonzero(c["daylight"] >= 0.5)), ("night", np.flatnonzero(c["daylight"] < 0.5))):
        pick = rng.choice(rows, size=min(300, len(rows)), replace=False) if len(rows) else rows
        from .tiles import to_tiles
        est = [tok.estimate_mode(to_tiles(np.asarray(val[r : r + 1]))[0]) for r in pick]
        truth = [(float(levels[level_index(c["daylight"][r : r + 1])[0]]), bool(c["sleeping"][r])) for r in pick]
        report["lighting_estimate"][name] = {
            "frames": int(len(pick)),
            "exact": float(np.mean([a == b for a, b in zip(est, truth)])) if len(pick) else None,
            "mean_abs_daylight_error": float(np.mean([abs(a[0] - b[0]) for a, b in zip(est, truth)])) if len(pick) else None,
        }
    print(report["lighting_estimate"], file=sys.stderr)
    out = Path(args.out)
    tok.save(out, report)
    for split in SPLITS:
        c = cols[split]
        np.savez(data.root / "cache" / f"{split}-tiles.npz", tokens=tokens[split].astype(np.int16),
                 level=level_index(c["daylight"]), sleeping=c["sleeping"], player_pos=c["player_pos"],
                 inventory=c["inventory"])
    print(f"wrote {display_path(out)} and the token caches", file=sys.stderr)


if __name__ == "__main__":
    main()
