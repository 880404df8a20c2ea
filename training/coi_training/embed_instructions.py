"""Embeds every phrasing of instructions/phrasings.toml with all-MiniLM-L6-v2 (Python side):

    python -m coi_training.embed_instructions --out models/weights

Writes ``instruction_embeddings.safetensors`` ([N, 384] ``embeddings``) and
``instruction_embeddings.json`` (the N texts, their events and whether held out). Training
uses the cache; the Rust text encoder is tested against it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from safetensors.torch import save_file

from .data import phrasings
from .text_encoder import MiniLM


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default="models/weights")
    args = ap.parse_args()
    model = MiniLM()
    rows = []
    for event, p in phrasings().items():
        rows += [{"text": t, "event": event, "held_out": False} for t in p["train"]]
        rows += [{"text": t, "event": event, "held_out": True} for t in p["held_out"]]
    emb = torch.stack([model.embed(r["text"]) for r in rows])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_file({"embeddings": emb.contiguous()}, str(out / "instruction_embeddings.safetensors"))
    (out / "instruction_embeddings.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(f"embed_instructions: {len(rows)} phrasings → {out}")


if __name__ == "__main__":
    main()
