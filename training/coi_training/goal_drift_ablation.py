"""The Goal Drift ablation side by side (the paper's Table 3): one `coi` Imaginator per variant of
the training triplets, trained with one budget and decoded as its own validation run chose, scored
on the test split's Goal Drift triplets (the same for every variant) and on `coi eval`'s tasks.

    python -m coi_training.goal_drift_ablation --root $COI_CACHE/train/goal-drift-ablation
    (after training/goal_drift_ablation.sh; writes docs/results/goal_drift_ablation.{md,json})
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from .data import PlayData, default_play_root
from .imagination_data import Phrasings, load_triplets, quality
from .imagination_report import load_net, run, score
from .tiles import Tokenizer

REPO = Path(__file__).resolve().parents[2]
TASKS = ["explore", "sapling", "wood", "drink", "stone"]
METRICS = ("next_event_changed", "next_event_unchanged", "next_event", "shift_accuracy", "tile_accuracy")


def measure(data: PlayData, weights: Path, split: str) -> dict:
    """The variant's imaginations of every test triplet, as instructed, with train phrasings."""
    tok = Tokenizer.load(weights / "tiles.safetensors")
    net, card = load_net(weights)
    test = load_triplets(data, split)
    phr = Phrasings(data, weights)
    text = phr.emb[phr.draw(test.event, np.random.default_rng(0))]
    r = run(net, tok, test, text, card["decoding"])
    instructed = np.flatnonzero(test.instructed)
    every = quality(tok, test, r["world"], r["shift"], r["inventory"], data.event_names)
    sub = quality(tok, test.take(instructed), r["world"][instructed], r["shift"][instructed],
                  r["inventory"][instructed], data.event_names)
    units = {c["task"]: (c["mean"], c["ci95"]) for c in json.loads((weights.parent / "eval" / "eval.json").read_text())}
    return {"train_triplets": card["train_triplets"], "steps": card["steps"], "selected_step": card["selected_step"],
            "train_wall_s": card["train_wall_s"], "decoding": card["decoding"],
            "validation_score": round(score(card["validation"]), 4),
            "test": {m: every[m] for m in METRICS}, "test_instructed": {m: sub[m] for m in METRICS},
            "units": units}


def markdown(rows: dict, split: str, seeds: int) -> str:
    ref = rows["goal_drift"]
    first = next(iter(rows.values()))
    s = [f"# Goal Drift ablation (the paper's Table 3, on Crafter)", "",
         f"One `coi` Imaginator per variant of the training triplets, each `{first['steps']}` steps of 128 "
         "(seed 0, the committed architecture; the checkpoint and the decoding chosen on the validation split by "
         "the mean of the changed / unchanged next-event accuracies), with the committed PolicyNet through the "
         "identity goal path. Produced by `training/goal_drift_ablation.sh` and "
         "`python -m coi_training.goal_drift_ablation`.", "",
         f"Imaginations: every {split}-split Goal Drift triplet (the same triplets for every variant, whatever "
         "it was trained on), imagined as instructed with train phrasings; strict next-event accuracy where the "
         "instructed item's count changes / does not.", "",
         "| variant | train triplets | step chosen | val. score | test: changed | unchanged | all | shift | tiles "
         "| instructed: changed | unchanged |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in rows.items():
        t, ti = r["test"], r["test_instructed"]
        s.append(f"| {name} | {r['train_triplets']:,} | {r['selected_step']} | {r['validation_score']:.3f} | "
                 f"{t['next_event_changed']:.3f} | {t['next_event_unchanged']:.3f} | {t['next_event']:.3f} | "
                 f"{t['shift_accuracy']:.3f} | {t['tile_accuracy']:.3f} | {ti['next_event_changed']:.3f} | "
                 f"{ti['next_event_unchanged']:.3f} |")
    s += ["", f"Units gained in 1000 steps, `coi eval --methods coi` (mean ± 95% CI over {seeds} evaluation seeds, "
          "a new goal every 10 frames); the last column is the mean over tasks of the ratio to goal_drift's row.", "",
          "| variant | " + " | ".join(TASKS) + " | mean ratio to goal_drift |", "|---|" + "---|" * (len(TASKS) + 1)]
    for name, r in rows.items():
        ratio = np.mean([r["units"][t][0] / max(ref["units"][t][0], 1e-9) for t in TASKS])
        cells = " | ".join(f"{r['units'][t][0]:.1f} ± {r['units'][t][1]:.1f}" for t in TASKS)
        s.append(f"| {name} | {cells} | {ratio:.2f} |")
    s += ["", "Decodings chosen on validation: " + "; ".join(f"{n}: {r['decoding']}" for n, r in rows.items()), ""]
    return "\n".join(s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", required=True, help="the ablation's folder: <variant>/weights and <variant>/eval")
    ap.add_argument("--variants", nargs="+", default=["goal_drift", "backward_only", "forward_only",
                                                       "backward_once_fixed"])
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--split", default="test")
    ap.add_argument("--out", default=str(REPO / "docs/results"))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data = PlayData(args.data)
    root = Path(args.root)
    rows = {v: measure(data, root / v / "weights", args.split) for v in args.variants}
    seeds = json.loads((root / args.variants[0] / "eval" / "config.json").read_text())["seeds"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "goal_drift_ablation.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "goal_drift_ablation.md").write_text(markdown(rows, args.split, seeds))
    print((out / "goal_drift_ablation.md").read_text())


if __name__ == "__main__":
    main()
