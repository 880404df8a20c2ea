"""How the episodes of one `coi eval` cell end, and how its actions compare with the scripted
expert's labels (recorded at every state where the oracle runs):

    python -m coi_training.cell_report runs/eval/stone-oracle

Prints, as JSON: episodes, deaths and the material of the tile each dead player stepped onto
last (Crafter's semantic ids by name), mean steps, and where labels exist, how often the expert
would press `do` or a move and what the policy pressed there.
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
from pathlib import Path

import numpy as np

from .data import _load_npz
from .semantic import CENTRE, DO, MATERIALS, MOVES


def episode(folder: Path) -> dict[str, np.ndarray]:
    keys = ("action", "expert_action", "semantic", "player_pos")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in keys}
    for chunk in sorted(glob.glob(str(folder / "chunk-*.npz"))):
        arrays = _load_npz(Path(chunk))
        for k in keys:
            parts[k].append(arrays[k])
    return {k: np.concatenate(v) for k, v in parts.items()}


def last_tile_entered(e: dict[str, np.ndarray]) -> str:
    """The material of the tile the player moved onto in its last step (before it was drawn there)."""
    pos = e["player_pos"].astype(int)
    dx, dy = pos[-1] - pos[-2]
    return MATERIALS.get(int(e["semantic"][-2][CENTRE + dx, CENTRE + dy]), "other")


def report(cell: Path) -> dict:
    steps, deaths, killers = [], 0, collections.Counter()
    actions, labels = [], []
    for meta_path in sorted(cell.glob("episodes/*/meta.json")):
        meta = json.loads(meta_path.read_text())
        if not meta["complete"]:
            continue
        e = episode(meta_path.parent)
        steps.append(len(e["action"]))
        if meta["died"]:
            deaths += 1
            killers[last_tile_entered(e)] += 1
        actions.append(e["action"])
        labels.append(e["expert_action"])
    a, x = np.concatenate(actions), np.concatenate(labels)
    out = {"cell": str(cell), "episodes": len(steps), "deaths": deaths,
           "last_tile_entered_by_the_dead": dict(killers), "mean_steps": float(np.mean(steps))}
    labelled = x >= 0
    if labelled.any():
        a, x = a[labelled], x[labelled]
        do, move = x == DO, np.isin(x, list(MOVES))
        out["labelled_states"] = int(labelled.sum())
        out["expert_do_share"] = float(do.mean())
        out["policy_do_where_expert_do"] = float((a[do] == DO).mean()) if do.any() else None
        out["policy_move_where_expert_do"] = float(np.isin(a[do], list(MOVES)).mean()) if do.any() else None
        out["policy_same_move_where_expert_moves"] = float((a[move] == x[move]).mean()) if move.any() else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cell", type=Path, help="a cell folder of `coi eval` (e.g. runs/eval/stone-oracle)")
    print(json.dumps(report(ap.parse_args().cell), indent=2))


if __name__ == "__main__":
    main()
