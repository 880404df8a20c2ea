"""The DAgger rounds side by side: per policy π_r, its closed-loop units on the fresh training
seeds of the rollouts it made (round r+1 of ``coi dagger``), its goal-reaching curve on the
validation split and, where ``select/`` holds them, its oracle units on one common set of
training seeds next to the expert's (the selection rule); writes ``dagger.md``, ``dagger.json``
and ``dagger.png``.

    python -m coi_training.dagger_report --out docs/results     (after training/dagger_rounds.sh)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .data import cache_root
from .goal_reaching import chart

TASKS = ["explore", "sapling", "wood", "drink", "stone"]
METHODS = {"oracle": "oracle", "unconditional": "no goal"}


def load(root: Path) -> list[dict]:
    rows = []
    for r in range(0, 100):
        curve = root / f"curve-{r}" / "goal_reaching.json"
        if not curve.exists():
            break
        row = {"policy": r, "curve": json.loads(curve.read_text())}
        rollouts = root / f"round-{r + 1}" / "eval.json"
        if rollouts.exists():
            cells = json.loads(rollouts.read_text())
            row["units"] = {(c["task"], c["method"]): (c["mean"], c["ci95"]) for c in cells}
            row["seeds"] = json.loads((root / f"round-{r + 1}" / "config.json").read_text())
        card = root / f"weights-{r}" / "policy_net.json"
        if card.exists():
            meta = json.loads(card.read_text())
            row["train_wall_s"] = meta["train_wall_s"]
            row["states"] = meta["dagger"]["samples"]
        picked = root / "select" / f"pi-{r}" / "eval.json"
        if picked.exists():
            row["select"] = {c["task"]: c["mean"] for c in json.loads(picked.read_text())}
        rows.append(row)
    expert = root / "select" / "expert" / "eval.json"
    if expert.exists():
        units = {c["task"]: c["mean"] for c in json.loads(expert.read_text())}
        for row in rows:
            if "select" in row:
                row["select_ratio"] = {t: row["select"][t] / units[t] for t in TASKS}
                row["select_mean_ratio"] = sum(row["select_ratio"].values()) / len(TASKS)
    return rows


def markdown(rows: list[dict]) -> str:
    s = ("| policy | DAgger states | train wall | " + " | ".join(f"{t} (oracle / no goal)" for t in TASKS)
         + " | val. reach g1 / g2 (mean Δ 2–10) | g2 at Δ = 10 | no goal |\n")
    s += "|---|---|---|" + "---|" * len(TASKS) + "---|---|---|\n"
    for row in rows:
        c = row["curve"]
        units = []
        for t in TASKS:
            got = [row.get("units", {}).get((t, m)) for m in METHODS]
            units.append(" / ".join(f"{g[0]:.1f}" if g else "–" for g in got))
        wall = f"{row['train_wall_s'] / 60:.1f} min" if "train_wall_s" in row else "(committed)"
        s += (f"| π{row['policy']} | {row.get('states', 0):,} | {wall} | " + " | ".join(units)
              + f" | {c['mean_over_deltas']['guidance 1']:.3f} / {c['mean_over_deltas']['guidance 2']:.3f}"
              + f" | {c['curves']['guidance 2']['10']:.2f} | {c['mean_over_deltas']['no goal']:.3f} |\n")
    if any("select_ratio" in r for r in rows):
        s += ("\nOn common training seeds (`select/`: 10 seeds from DAGGER_SEEDS offset 40, 500 steps), the oracle "
              "row's units as a share of the expert's on the same seeds:\n\n| policy | "
              + " | ".join(TASKS) + " | mean share |\n|---|" + "---|" * (len(TASKS) + 1) + "\n")
        for row in rows:
            if "select_ratio" in row:
                s += (f"| π{row['policy']} | " + " | ".join(f"{row['select'][t]:.1f} ({row['select_ratio'][t]:.0%})"
                                                          for t in TASKS)
                      + f" | {row['select_mean_ratio']:.0%} |\n")
    return s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", default=str(cache_root() / "dagger"))
    ap.add_argument("--out", default="docs/results")
    args = ap.parse_args()
    rows = load(Path(args.root))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    first = rows[0]["curve"]
    merged = {"deltas": first["deltas"], "trials_per_point": first["trials_per_point"], "curves": {}, "ci95": {}}
    for row in rows:
        c = row["curve"]
        merged["curves"][f"π{row['policy']}, guidance 2"] = c["curves"]["guidance 2"]
        merged["ci95"][f"π{row['policy']}, guidance 2"] = c["ci95"]["guidance 2"]
    merged["curves"]["no goal (π0)"] = first["curves"]["no goal"]
    chart({**merged, "curves": {k.replace("π", "pi "): v for k, v in merged["curves"].items()},
           "ci95": {k.replace("π", "pi "): v for k, v in merged["ci95"].items()}}, out / "dagger.png")
    table = markdown(rows)
    (out / "dagger.md").write_text(table)
    (out / "dagger.json").write_text(json.dumps([{k: v for k, v in r.items() if k != "units"} |
                                                 {"units": {f"{t}/{m}": v for (t, m), v in r.get("units", {}).items()}}
                                                 for r in rows], indent=1))
    print(table)


if __name__ == "__main__":
    main()
