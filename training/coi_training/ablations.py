"""The ablations side by side (the paper's Table 3 and Fig. 7, on Crafter): one `coi` Imaginator
per row, all trained with one budget, each decoded as its own validation run chose, scored on the
test split's Goal Drift triplets (the same for every row) and, where the runtime can serve it, on
`coi eval`'s tasks with the committed PolicyNet.

    python -m coi_training.ablations --root $COI_CACHE/train/goal-drift-ablation --family collect_sapling
    (after training/ablations.sh; writes docs/results/ablations.{md,json})

Rows: the Goal Drift variants (``<root>/<variant>``), learned goal queries over MiniLM's token
states instead of the sentence embedding (``<root>/goal_queries``), and the imaginator and text
prior trained without one family of instructions (``<root>/without_<family>``). The reference row
of each comparison comes first (goal_drift).
"""

from __future__ import annotations

import argparse
import hashlib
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


def units(folder: Path) -> dict:
    """(task, method) → (mean, ci95) of a `coi eval` folder; empty where it has not run."""
    path = folder / "eval.json"
    if not path.exists():
        return {}
    return {f"{c['task']}/{c['method']}": (c["mean"], c["ci95"]) for c in json.loads(path.read_text())}


# What `measure` reads of a row's weights, and the modules that compute it: a row whose files
# and measuring code are unchanged is not measured again.
MEASURED_FROM = ("imaginator.json", "imaginator.safetensors", "tiles.safetensors", "instruction_embeddings.json",
                 "instruction_embeddings.safetensors")
MEASURED_BY = ("imagination_data.py", "imagination_report.py", "imaginator.py", "tiles.py")


def measured(data: PlayData, row: Path, split: str) -> dict:
    """`measure` of a row, kept in ``<row>/measured.json`` with a hash of the files it read (its
    weights, the triplets), of the code that measures and of the split; the units are read fresh (its `coi eval` may be newer)."""
    h = hashlib.sha256(split.encode())
    h.update((data.root / "index" / "triplets.npz").read_bytes())
    for name in MEASURED_FROM:
        h.update((row / "weights" / name).read_bytes())
    for name in MEASURED_BY:
        h.update((Path(__file__).parent / name).read_bytes())
    key, path = h.hexdigest(), row / "measured.json"
    kept = json.loads(path.read_text()) if path.exists() else {}
    if kept.get("key") != key:
        kept = {"key": key, "measured": measure(data, row, split)}
        path.write_text(json.dumps(kept) + "\n")
    return kept["measured"] | {"units": units(row / "eval")}


def measure(data: PlayData, row: Path, split: str) -> dict:
    """A row's imaginations of every test triplet, as instructed, with train and held-out phrasings."""
    weights = row / "weights"
    tok = Tokenizer.load(weights / "tiles.safetensors")
    net, card = load_net(weights)
    test = load_triplets(data, split)
    phr = Phrasings(data, weights, states=net.cfg.text_conditioning == "goal_queries")
    instructed = np.flatnonzero(test.instructed)
    out = {"train_triplets": card["train_triplets"], "steps": card["steps"], "selected_step": card["selected_step"],
           "train_wall_s": card["train_wall_s"], "decoding": card["decoding"], "command": card["command"],
           "validation_score": round(score(card["validation"]), 4)}
    for name, held in (("test", False), ("test_held_out_phrasings", True)):
        text = phr.emb[phr.draw(test.event, np.random.default_rng(0), held_out=held)]
        r = run(net, tok, test, text, card["decoding"])
        every = quality(tok, test, r["world"], r["shift"], r["inventory"], data.event_names)
        sub = quality(tok, test.take(instructed), r["world"][instructed], r["shift"][instructed],
                      r["inventory"][instructed], data.event_names)
        out[name] = {m: every[m] for m in METRICS} | {"events": every["events"]}
        out[f"{name}_instructed"] = {m: sub[m] for m in METRICS} | {"events": sub["events"]}
    return out


def f3(v) -> str:
    return "—" if v is None else f"{v:.3f}"


def imagination_rows(rows: dict, names: list[str]) -> list[str]:
    s = ["| row | train triplets | step chosen | val. score | test: changed | unchanged | all | shift | tiles "
         "| instructed: changed | unchanged | held-out phrasings, instructed: changed | unchanged |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        r = rows[name]
        t, ti, hi = r["test"], r["test_instructed"], r["test_held_out_phrasings_instructed"]
        s.append(f"| {name} | {r['train_triplets']:,} | {r['selected_step']} | {r['validation_score']:.3f} | "
                 f"{f3(t['next_event_changed'])} | {f3(t['next_event_unchanged'])} | {f3(t['next_event'])} | "
                 f"{f3(t['shift_accuracy'])} | {f3(t['tile_accuracy'])} | {f3(ti['next_event_changed'])} | "
                 f"{f3(ti['next_event_unchanged'])} | {f3(hi['next_event_changed'])} | {f3(hi['next_event_unchanged'])} |")
    return s


def units_rows(rows: dict, names: list[str], seeds: int, ref_name: str = "goal_drift") -> list[str]:
    ref = rows[names[0]]
    s = ["", f"Units gained in 1000 steps, `coi eval --methods coi` (mean ± 95% CI over {seeds} evaluation seeds, a "
         f"new goal every 10 frames); the last column is the mean over tasks of the ratio to {ref_name}'s row.", "",
         "| row | " + " | ".join(TASKS) + f" | mean ratio to {ref_name} |", "|---|" + "---|" * (len(TASKS) + 1)]
    for name in names:
        u, ru = rows[name]["units"], ref["units"]
        ratio = np.mean([u[f"{t}/coi"][0] / max(ru[f"{t}/coi"][0], 1e-9) for t in TASKS])
        cells = " | ".join(f"{u[f'{t}/coi'][0]:.1f} ± {u[f'{t}/coi'][1]:.1f}" for t in TASKS)
        s.append(f"| {name} | {cells} | {ratio:.2f} |")
    return s


def markdown(rows: dict, variants: list[str], family: str | None, split: str, seeds: int) -> str:
    ref = rows["goal_drift"]
    s = ["# Ablations (the paper's Table 3 and Fig. 7, on Crafter)", "",
         f"Every row is one `coi` Imaginator trained for {ref['steps']} steps of 128 (seed 0, the committed "
         "architecture), its checkpoint and decoding chosen on the validation split by the mean of the changed / "
         "unchanged next-event accuracies, and served to the committed PolicyNet through the identity goal path. "
         "The committed imaginator is the goal_drift row's recipe run for 3,000 steps. Produced by "
         "`training/ablations.sh` and `python -m coi_training.ablations`; the test split and the evaluation "
         "seeds only report.", "",
         f"Imaginations: every {split}-split Goal Drift triplet (the same for every row, whatever it was trained "
         "on), imagined as instructed; strict next-event accuracy where the instructed item's count changes / does "
         "not, over all triplets and over the instructed ones (the expert was following the instruction), with "
         "train phrasings and with held-out ones. Training: "
         f"{sum(r['train_wall_s'] for r in rows.values() if 'train_wall_s' in r) / 60:.0f} min of step time over the "
         "rows on this machine.", "",
         "## Goal Drift variants (training data)", ""]
    s += imagination_rows(rows, variants)
    s += units_rows(rows, variants, seeds)
    if "goal_queries" in rows:
        pair = {"sentence": ref, "goal_queries": rows["goal_queries"]}
        s += ["", "## Conditioning", "",
              "`sentence` (goal_drift's row, the committed design, the paper's InstructPix2Pix row): the instruction's "
              "MiniLM sentence embedding projected to 4 tokens. `goal_queries`: 4 learned queries read MiniLM's token "
              "states in one cross-attention block (the paper's [GOAL] tokens and Q-Former, scaled down); "
              "imaginator-proc gives such a model the token states.", ""]
        s += imagination_rows(pair, list(pair))
        s += units_rows(pair, list(pair), seeds, ref_name="sentence")
    if family:
        fam = rows[f"without_{family}"]
        task = family.removeprefix("collect_")
        committed_prior = rows.get("text_prior_committed", {}).get("units", {})
        s += ["", f"## A family held out: {family}", "",
              f"The imaginator (and the text prior) trained and chosen without any triplet, pair or phrasing of "
              f"{family}; its test triplets and the `{task}` task are then new to them. Test triplets of "
              f"{family}, instructed, train / held-out phrasings:", "",
              "| row | changed | unchanged | shift | tiles | held-out phrasings: changed | unchanged |",
              "|---|---|---|---|---|---|---|"]
        for name, r in (("trained with it (goal_drift)", ref), (f"without {family}", fam)):
            e, h = r["test_instructed"]["events"][family], r["test_held_out_phrasings_instructed"]["events"][family]
            s.append(f"| {name} | {f3(e.get('next_event_changed'))} | {f3(e.get('next_event_unchanged'))} | "
                     f"{f3(e['shift_accuracy'])} | {f3(e['tile_accuracy'])} | {f3(h.get('next_event_changed'))} | "
                     f"{f3(h.get('next_event_unchanged'))} |")
        s += ["", f"Closed loop, `{task}` ({seeds} evaluation seeds × 1000 steps, units, mean ± 95% CI):", "",
              "| method | trained with it | without it | kept |", "|---|---|---|---|"]
        pairs = (("coi", ref["units"].get(f"{task}/coi"), fam["units"].get(f"{task}/coi")),
                 ("text-prior", committed_prior.get(f"{task}/text-prior"), fam["units"].get(f"{task}/text-prior")))
        for method, a, b in pairs:
            if a and b:
                s.append(f"| {method} | {a[0]:.1f} ± {a[1]:.1f} | {b[0]:.1f} ± {b[1]:.1f} | {b[0] / max(a[0], 1e-9):.0%} |")
        s += ["", "The text prior's row trained with it is the committed text prior (its recipe is the held-out "
              "one's, with every family)."]
    s += ["", "Decodings chosen on validation: " + "; ".join(f"{n}: {r['decoding']}" for n, r in rows.items()
                                                            if "decoding" in r), ""]
    return "\n".join(s)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", required=True, help="the ablations' folder: <row>/weights and <row>/eval")
    ap.add_argument("--variants", nargs="+", default=["goal_drift", "backward_only", "forward_only",
                                                       "backward_once_fixed"])
    ap.add_argument("--family", help="the event held out in <root>/without_<family>")
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--split", default="test")
    ap.add_argument("--out", default=str(REPO / "docs/results"))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    data = PlayData(args.data)
    root = Path(args.root)
    names = list(args.variants) + [n for n in ("goal_queries",) if (root / n / "eval" / "eval.json").exists()]
    if args.family:
        names.append(f"without_{args.family}")
    rows = {n: measured(data, root / n, args.split) for n in names}
    if args.family:
        rows["text_prior_committed"] = {"units": units(root / "text_prior_committed" / "eval")}
    seeds = json.loads((root / args.variants[0] / "eval" / "config.json").read_text())["seeds"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablations.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "ablations.md").write_text(markdown(rows, list(args.variants), args.family, args.split, seeds))
    print((out / "ablations.md").read_text())


if __name__ == "__main__":
    main()
