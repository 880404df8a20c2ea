"""Golden vectors of the tile tokenizer, checked by the Rust twin without Python:

    python -m coi_training.tiles_golden [--data $COI_CACHE/play]

Validation frames (daylight, night, sleeping) → estimated lighting mode, tokens, the decoded
frame and the inventory read from the tokens, in ``models/weights/tiles.golden.safetensors``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from safetensors.numpy import save_file

from .data import PlayData, default_play_root
from .tiles import Tokenizer, daylight_levels

WEIGHTS = Path(__file__).resolve().parents[2] / "models" / "weights"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default=default_play_root())
    args = ap.parse_args()
    data = PlayData(args.data)
    path = WEIGHTS / "tiles.safetensors"
    tok = Tokenizer.load(path)
    tok.save(path, json.loads(path.with_suffix(".json").read_text()))  # the file as this code writes it
    frames = data.frames("validation").frames
    cols = np.load(data.root / "cache" / "validation-tiles.npz")
    levels = daylight_levels()
    rng = np.random.default_rng(3)
    lit = levels[cols["level"]]
    unlit = np.flatnonzero(lit == 1.0)
    day = np.flatnonzero((lit >= 0.5) & (lit < 1.0) & (cols["sleeping"] == 0))
    night = np.flatnonzero(lit < 0.5)
    asleep = np.flatnonzero(cols["sleeping"] == 1)
    rows = np.concatenate([rng.choice(unlit, 2, replace=False), rng.choice(day, 2, replace=False), rng.choice(night, 2, replace=False),
                           rng.choice(asleep, 2, replace=False)])
    out = {k: [] for k in ("frame", "tokens", "level", "sleeping", "decoded", "inventory")}
    for r in rows:
        f = np.asarray(frames[r])
        tokens, (d, s) = tok.encode_frame(f)
        out["frame"].append(f)
        out["tokens"].append(tokens.astype(np.int64))
        out["level"].append(int(np.flatnonzero(levels == np.float32(d))[0]))
        out["sleeping"].append(int(s))
        out["decoded"].append(tok.decode(tokens[None], (d, s))[0])
        out["inventory"].append(tok.read_inventory(tokens[None])[0].astype(np.int64))
    save_file({k: np.ascontiguousarray(np.stack(v)) for k, v in out.items()},
              str(WEIGHTS / "tiles.golden.safetensors"))
    print(f"tiles_golden: {len(rows)} frames, levels {out['level']}, sleeping {out['sleeping']}")


if __name__ == "__main__":
    main()
