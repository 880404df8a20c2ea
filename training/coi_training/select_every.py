"""Choose a goal producer's k (a new goal every k frames) on training seeds.

    coi dagger --out DIR_K --methods coi --seeds 20 --offset 40 --steps 500 --every K --synchronous
    python -m coi_training.select_every --methods coi,memory --expert DIR_10 10=DIR_10 4=DIR_4 2=DIR_2

Each ``K=DIR`` is one ``coi dagger`` run of the methods at that k, on the same training seeds as
the run that holds the expert row (``--expert``). Rule, the one the oracle's k and the goal path
were chosen by: the largest mean share of the expert's units over the tasks. Prints the table
(markdown) and, beside the winner, the paired difference to the runner-up over seeds (each seed's
share of the expert's mean, averaged over tasks), so a narrow win reads as one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

RULE = ("the largest mean share of the expert's units over the five tasks on the same training seeds; "
        "a tie goes to the larger k (fewer goals to make)")


def cells(folder: Path) -> dict[tuple[str, str], dict]:
    """Every finished cell of a run (``<task>-<method>/cell.json``: a run's ``eval.json`` holds
    only the methods of its last invocation)."""
    found = (json.loads(f.read_text()) for f in sorted(folder.glob("*/cell.json")))
    return {(c["task"], c["method"]): c for c in found}


def select(method: str, expert: Path, runs: dict[int, Path]) -> dict:
    ref = cells(expert)
    tasks = json.loads((expert / "config.json").read_text())["tasks"]
    seeds = {json.loads((f / "config.json").read_text())["first_seed"] for f in [expert, *runs.values()]}
    if len(seeds) != 1:
        raise SystemExit(f"the runs start at different seeds: {sorted(seeds)}")
    expert_mean = {t: ref[(t, "expert")]["mean"] for t in tasks}
    rows = {}
    for k, folder in sorted(runs.items(), reverse=True):
        got = cells(folder)
        units = {t: np.array(got[(t, method)]["units"]) for t in tasks}
        per_seed = np.mean([units[t] / expert_mean[t] for t in tasks], axis=0)
        rows[k] = {"units": {t: float(u.mean()) for t, u in units.items()},
                   "share": {t: float(units[t].mean() / expert_mean[t]) for t in tasks},
                   "mean_share": float(per_seed.mean()), "per_seed_share": per_seed.tolist(),
                   "missed_deadlines": int(sum(sum(got[(t, method)]["missed_deadlines"]) for t in tasks))}
    ranked = sorted(rows, key=lambda k: (rows[k]["mean_share"], k), reverse=True)
    best, second = ranked[0], ranked[1] if len(ranked) > 1 else None
    out = {"method": method, "rule": RULE, "first_seed": seeds.pop(), "tasks": tasks,
           "expert": expert_mean, "rows": {str(k): v for k, v in rows.items()}, "chosen": best}
    if second is not None:
        d = np.array(rows[best]["per_seed_share"]) - np.array(rows[second]["per_seed_share"])
        out["margin"] = {"over": second, "mean": float(d.mean()), "se": float(d.std(ddof=1) / np.sqrt(len(d)))}
    return out


def markdown(r: dict) -> str:
    expert = " | ".join(f"{r['expert'][t]:.2f}" for t in r["tasks"])
    lines = [f"| k | {' | '.join(r['tasks'])} | mean share | missed deadlines |",
             "|---|" + "---|" * (len(r["tasks"]) + 2),
             f"| expert | {expert} | 1 | – |"]
    for k, row in r["rows"].items():
        cols = " | ".join(f"{row['units'][t]:.2f} ({row['share'][t]:.0%})" for t in r["tasks"])
        name = f"**{k}, chosen**" if int(k) == r["chosen"] else k
        lines.append(f"| {name} | {cols} | {row['mean_share']:.3f} | {row['missed_deadlines']} |")
    if "margin" in r:
        m = r["margin"]
        lines.append(f"\nk = {r['chosen']} over k = {m['over']}: a paired difference of {m['mean']:+.3f} "
                     f"± {m['se']:.3f} (s.e. over seeds) in the share of the expert.")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--methods", required=True, help="the methods' slugs in the runs, e.g. coi,memory")
    p.add_argument("--expert", type=Path, required=True, help="the run that holds the expert row")
    p.add_argument("--out", type=Path, help="write NAME.md and NAME.json here (e.g. docs/results/goal_interval)")
    p.add_argument("runs", nargs="+", help="K=DIR: the methods' run at k = K")
    args = p.parse_args()
    runs = {int(k): Path(d) for k, d in (a.split("=", 1) for a in args.runs)}
    results = {m: select(m, args.expert, runs) for m in args.methods.split(",")}
    first = next(iter(results.values()))
    cfg = json.loads((args.expert / "config.json").read_text())
    text = (f"# Goal interval k per goal producer (training seeds)\n\n`training/goal_interval.sh`: each k one "
            f"`coi dagger --synchronous` run with the committed weights, {cfg['seeds']} seeds from {first['first_seed']} "
            f"(the DAgger range), {cfg['steps']} steps, goals made from the frame they start at, as `coi eval` "
            f"makes them; the evaluation seeds were not used. Rule, fixed before the runs: {RULE}. Units and "
            f"(in brackets) their share of the expert's on the same seeds.\n\n") + "\n".join(
        f"## `{m}`\n\n{markdown(r)}" for m, r in results.items())
    if args.out:
        args.out.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
        args.out.with_suffix(".md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
