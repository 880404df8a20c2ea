"""How well can *anything* that sees the player's surroundings tell whether the instructed item's
count changes within a Goal Drift triplet's k steps? A privileged estimate of the ceiling of strict
next-event accuracy:

    python -m coi_training.next_event_ceiling [--frame-only] [--epochs 4] [--out FILE.json]

(about 16 min on 2 cores after `coi collect` and `coi drift`; it writes
``docs/results/next_event_ceiling.json``, or ``next_event_frame_only.json`` with ``--frame-only``,
and the ``.md`` beside it, with the `coi` Imaginator's own operating point from
``docs/results/imagination.json`` on the same test triplets).

A small CNN reads, for every triplet's observation, what no Imaginator gets: the recorded semantic
map 12 tiles around the player (25×25, Crafter's ids one-hot, more than the 9×7 view a frame
shows), the exact inventory, k, the event, and the instruction the expert was really following
(which the runtime never knows: it imagines as instructed). It is trained on the train split
(binary cross-entropy on "the count of the event's item differs at the sub-goal", and
cross-entropy on that count itself), its epoch chosen on validation, and reported on test,
overall and on the instructed triplets: at every threshold the share right where the count
changes (TPR) and where it does not (TNR), so the operating points it can reach are the whole
ROC. Twice: *detected*, a change called a change, and *exact*, a change called with the count
the sub-goal shows (the likeliest count other than the current one), which is what strict
next-event accuracy asks of an imagined frame. If no threshold of this privileged classifier
reaches (≥ 0.8, ≥ 0.9) even detecting, no Imaginator that sees one frame can reach it on these
triplets either, short of a classifier that extracts more from a frame than this one from a
superset of it.

``--frame-only`` gives the same classifier only what a frame shows (the 9×7 view of the map, the
inventory, k, the event as the instruction in force): what an Imaginator's input allows.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .data import PlayData, default_play_root, load_episode_arrays
from .event_timing import auc
from .imagination_data import EVENT_ITEM, event_in_force
from .semantic import CENTRE
from .tiles import ITEMS, MAX_COUNT

RADIUS = 12  # semantic tiles on each side of the player
IDS = 19  # Crafter's semantic ids (materials, then objects)
MAX_K = 16
AT_COI = "best TPR at coi's TNR"
COUNTS = MAX_COUNT + 1
DETECTED = "next_event_changed_detected"  # the imagination report's: a change imagined, any count


def split_features(data: PlayData, split: str, frame_only: bool) -> dict[str, np.ndarray]:
    """Every item-event triplet of ``split``: semantic crops, inventory, k, event, instruction in force, label.
    ``frame_only``: only the 9×7 view of the crop (the rest "none") and the triplet's own event
    as the instruction in force (as the runtime imagines)."""
    t = data.triplets("goal_drift", split)
    names = np.array(data.event_names)[t["event"]]
    keep = np.isin(names, list(EVENT_ITEM))
    t = {k: v[keep] for k, v in t.items()}
    events = sorted(EVENT_ITEM)
    n = len(t["episode"])
    crop = np.zeros((n, 2 * RADIUS + 1, 2 * RADIUS + 1), np.uint8)
    inv = np.zeros((n, len(ITEMS)), np.float32)
    label = np.zeros(n, np.float32)
    cur_count, goal_count = np.zeros(n, np.int64), np.zeros(n, np.int64)
    for ep in np.unique(t["episode"]):
        rows = np.flatnonzero(t["episode"] == ep)
        folder = data.root / data.episode_list[ep].path
        a = load_episode_arrays(folder, ("semantic", "inventory"))
        obs, goal = t["obs"][rows], t["goal"][rows]
        crop[rows] = a["semantic"][obs, CENTRE - RADIUS : CENTRE + RADIUS + 1, CENTRE - RADIUS : CENTRE + RADIUS + 1]
        cur_inv = np.minimum(a["inventory"][obs], MAX_COUNT)
        goal_inv = np.minimum(a["inventory"][goal], MAX_COUNT)
        inv[rows] = cur_inv
        item = np.array([ITEMS.index(EVENT_ITEM[data.event_names[e]]) for e in t["event"][rows]])
        label[rows] = cur_inv[np.arange(len(rows)), item] != goal_inv[np.arange(len(rows)), item]
        cur_count[rows], goal_count[rows] = cur_inv[np.arange(len(rows)), item], goal_inv[np.arange(len(rows)), item]
    in_force = np.array([1 + events.index(name) if name in events else 0
                         for name in event_in_force(data, t["episode"], t["obs"])], np.int64)
    event = np.array([events.index(data.event_names[e]) for e in t["event"]])
    instructed = in_force == 1 + event
    if frame_only:
        view = np.zeros_like(crop)
        view[:, RADIUS - 4 : RADIUS + 5, RADIUS - 3 : RADIUS + 4] = crop[:, RADIUS - 4 : RADIUS + 5, RADIUS - 3 : RADIUS + 4]
        crop, in_force = view, 1 + event
    return {"crop": crop, "inventory": inv, "k": np.minimum(t["k"], MAX_K).astype(np.int64), "event": event,
            "in_force": in_force, "instructed": instructed, "label": label, "cur_count": cur_count,
            "goal_count": goal_count}


class Ceiling(nn.Module):
    def __init__(self, events: int, width: int = 64):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(IDS, width, 3, padding=1), nn.ReLU(), nn.Conv2d(width, width, 3, padding=1, stride=2), nn.ReLU(),
            nn.Conv2d(width, width, 3, padding=1, stride=2), nn.ReLU(), nn.Conv2d(width, width, 3, padding=1), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1))
        self.event = nn.Embedding(events, width)
        self.in_force = nn.Embedding(events + 1, width)
        self.k = nn.Embedding(MAX_K + 1, width)
        self.centre = nn.Linear(IDS * 9, width)  # the player's 3×3 neighbourhood, exactly
        self.head = nn.Sequential(nn.Linear(4 * width + width + len(ITEMS) * (MAX_COUNT + 1), 256), nn.ReLU(),
                                  nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, 1 + COUNTS))

    def forward(self, crop, inventory, k, event, in_force):
        x = F.one_hot(crop.long(), IDS).permute(0, 3, 1, 2).float()
        near = x[:, :, RADIUS - 1 : RADIUS + 2, RADIUS - 1 : RADIUS + 2].flatten(1)
        inv = F.one_hot(inventory.long(), MAX_COUNT + 1).flatten(1).float()
        h = torch.cat([self.conv(x).flatten(1), self.event(event), self.in_force(in_force), self.k(k),
                       self.centre(near), inv], 1)
        return self.head(h)  # [B, 1 + COUNTS]: change logit, the sub-goal count's logits


def predict(net: Ceiling, f: dict[str, np.ndarray], batch: int = 2048) -> tuple[np.ndarray, np.ndarray]:
    """P(the count changes) and whether a change would be called with the sub-goal's count (the
    likeliest count other than the current one)."""
    net.eval()
    out = []
    with torch.no_grad():
        for s in range(0, len(f["label"]), batch):
            sl = slice(s, s + batch)
            out.append(net(*(torch.as_tensor(f[k][sl]) for k in ("crop", "inventory", "k", "event", "in_force"))))
    net.train()
    logits = torch.cat(out).numpy()
    counts = logits[:, 1:].copy()
    counts[np.arange(len(counts)), f["cur_count"]] = -np.inf
    return 1 / (1 + np.exp(-logits[:, 0])), counts.argmax(1) == f["goal_count"]


def roc(p: np.ndarray, label: np.ndarray, exact: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(TPR, TNR) at every threshold, from "always changed" to "never"; with ``exact`` a change
    counts as found only where ``exact`` (its count right)."""
    ths = np.unique(np.concatenate([p, [np.inf]]))
    neg = np.sort(p[label == 0])
    found = np.sort(p[(label == 1) & (True if exact is None else exact)])
    tpr = (len(found) - np.searchsorted(found, ths, side="left")) / max(int((label == 1).sum()), 1)
    tnr = np.searchsorted(neg, ths, side="left") / max(len(neg), 1)
    return tpr, tnr


def operating_points(p: np.ndarray, label: np.ndarray, exact: np.ndarray, coi_tnr: float | None = None) -> dict:
    """The ROC's best points for the done-when, detecting a change and with its exact count:
    TNR at TPR ≥ 0.8 (0 where no threshold reaches that TPR: the exact count's TPR stops at
    the share of changes whose count the classifier names), TPR at TNR ≥ 0.9, whether one
    threshold gives both, and (with ``coi_tnr``) the best TPR at the Imaginator's own TNR."""
    out = {"n": int(len(label)), "changed share": float(label.mean()), "auc": auc(p, label),
           "exact count share of the changes": float(exact[label == 1].mean())}
    for name, ex in (("", None), (" (exact count)", exact)):
        tpr, tnr = roc(p, label, ex)
        out |= {f"best TNR at TPR >= 0.8{name}": float(tnr[tpr >= 0.8].max()) if (tpr >= 0.8).any() else 0.0,
                f"best TPR at TNR >= 0.9{name}": float(tpr[tnr >= 0.9].max()),
                f"both reached{name}": bool(((tpr >= 0.8) & (tnr >= 0.9)).any())}
        if coi_tnr is not None:
            out[AT_COI + name] = float(tpr[tnr >= coi_tnr].max())
    return out


def coi_points(path: Path) -> dict[str, dict[str, float]]:
    """The `coi` Imaginator's (TPR, TNR) = next event where the count changes / does not, per
    part and per event, from the imagination report (the test split), and where the report has
    it the share of the changes it imagines as some change (``detected``)."""
    if not path.is_file():
        return {}
    r = json.loads(path.read_text())
    parts = {"all": r["coi"], "instructed": r["instructed"]["coi"]}
    out = {}
    for part, d in parts.items():
        ev = {e: v for e, v in d["events"].items() if e in EVENT_ITEM}
        n = {e: v["triplets"] * v["changed_share"] for e, v in ev.items()}
        m = {e: v["triplets"] * (1 - v["changed_share"]) for e, v in ev.items()}
        out[part] = {"TPR": sum(ev[e]["next_event_changed"] * n[e] for e in ev) / sum(n.values()),
                     "TNR": sum(ev[e]["next_event_unchanged"] * m[e] for e in ev) / sum(m.values())}
        if all(DETECTED in v for v in ev.values()):
            out[part]["detected"] = sum(ev[e][DETECTED] * n[e] for e in ev) / sum(n.values())
        if part == "all":
            out.update({e: {"TPR": v["next_event_changed"], "TNR": v["next_event_unchanged"],
                            **({"detected": v[DETECTED]} if DETECTED in v else {})} for e, v in ev.items()})
    return out


def markdown(result: dict) -> str:
    sees = ("what the frame shows: the recorded semantic map of the 9×7 view, the exact inventory, k and the "
            "event, which stands for the instruction in force in every triplet, as the runtime's does"
            if result["frame only"] else
            "the recorded semantic map 12 tiles around the player, the exact inventory, k, the event and the "
            "instruction really in force, none of which an Imaginator gets beyond its one frame")
    title = "what a frame says" if result["frame only"] else "a privileged ceiling"
    flag = " --frame-only" if result["frame only"] else ""
    lines = [f"# Strict next event: {title} (test split)", "",
             f"Produced by `python -m coi_training.next_event_ceiling{flag}` (a classifier that sees {sees}). "
             f"Trained on the train split, epoch {result['chosen epoch (validation AUC)']} chosen on validation "
             f"(AUC {result['validation AUC']:.3f}); the test split only reports. TPR: right where the instructed "
             "item's count changes within k (the done-when asks ≥ 0.8); TNR: where it does not (≥ 0.9). "
             "*Detected*: a change called a change; *exact*: called with the count the sub-goal shows, what strict "
             "next-event accuracy asks (the classifier's likeliest other count; `coi`'s imagined count). "
             + (f"`coi`: the committed Imaginator on the test split as its report measured it "
              f"(`docs/results/imagination.json`: {result['coi triplets']:,} test triplets with explore's, "
              f"here {result['test triplets']:,}; the two runs may have met different collections of the play data)."
              if result.get("coi triplets") else "No imagination report was found for `coi`'s points."), "",
             "| triplets | n | changed share | classifier's AUC | detected: its best TNR at TPR ≥ 0.8 | detected: best TPR "
             "at TNR ≥ 0.9 | exact: best TPR at TNR ≥ 0.9 | both at once (detected / exact) | `coi` TPR exact / detected, "
             "TNR | classifier's best TPR at `coi`'s TNR, exact / detected |", "|---|---|---|---|---|---|---|---|---|---|"]
    rows = [(part, result["test"][part]) for part in ("all", "instructed")]
    rows += [(e, r) for e, r in result["test per event"].items()]
    coi = result.get("coi", {})
    yes = lambda b: "yes" if b else "no"  # noqa: E731
    for name, r in rows:
        c = coi.get(name)
        cp = (f"{c['TPR']:.3f} / {c['detected']:.3f}, {c['TNR']:.3f}" if c and "detected" in c
              else f"{c['TPR']:.3f} / –, {c['TNR']:.3f}" if c else "–")
        at = f"{r[AT_COI + ' (exact count)']:.3f} / {r[AT_COI]:.3f}" if AT_COI in r else "–"
        lines.append(f"| {name} | {r['n']:,} | {r['changed share']:.3f} | {r['auc']:.3f} | {r['best TNR at TPR >= 0.8']:.3f} "
                     f"| {r['best TPR at TNR >= 0.9']:.3f} | {r['best TPR at TNR >= 0.9 (exact count)']:.3f} "
                     f"| {yes(r['both reached'])} / {yes(r['both reached (exact count)'])} | {cp} | {at} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frame-only", action="store_true",
                    help="see only what a frame shows (the 9×7 view; the instruction as the triplet's event)")
    ap.add_argument("--out", help="default: docs/results/next_event_ceiling.json, or next_event_frame_only.json")
    ap.add_argument("--imagination", default="docs/results/imagination.json", help="the imagination report, for coi's points")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    started = time.time()
    data = PlayData(args.data)
    feats = {s: split_features(data, s, args.frame_only) for s in ("train", "validation", "test")}
    print(", ".join(f"{s} {len(f['label']):,} triplets" for s, f in feats.items()), f"({time.time() - started:.0f} s)")
    events = sorted(EVENT_ITEM)
    net = Ceiling(len(events))
    opt = torch.optim.AdamW(net.parameters(), lr=1e-3, weight_decay=1e-4)
    tr = feats["train"]
    best = (-1.0, None, -1)
    for epoch in range(args.epochs):
        order = rng.permutation(len(tr["label"]))
        for s in range(0, len(order), args.batch):
            rows = order[s : s + args.batch]
            x = [torch.as_tensor(tr[k][rows]) for k in ("crop", "inventory", "k", "event", "in_force", "label", "goal_count")]
            out = net(*x[:5])
            loss = F.binary_cross_entropy_with_logits(out[:, 0], x[5]) + F.cross_entropy(out[:, 1:], x[6])
            opt.zero_grad()
            loss.backward()
            opt.step()
        p, _ = predict(net, feats["validation"])
        a = auc(p, feats["validation"]["label"])
        print(f"epoch {epoch + 1}: validation AUC {a:.4f} ({time.time() - started:.0f} s)")
        if a > best[0]:
            best = (a, {k: v.clone() for k, v in net.state_dict().items()}, epoch + 1)
    net.load_state_dict(best[1])
    te = feats["test"]
    p, exact = predict(net, te)
    coi = coi_points(Path(args.imagination))
    tnr_of = lambda name: coi[name]["TNR"] if name in coi else None  # noqa: E731
    ins = te["instructed"]
    result = {"frame only": args.frame_only, "chosen epoch (validation AUC)": best[2], "validation AUC": best[0],
              "wall_s": round(time.time() - started), "test triplets": len(data.triplets("goal_drift", "test")["episode"]),
              "coi triplets": json.loads(Path(args.imagination).read_text())["triplets"] if coi else None,
              "test": {"all": operating_points(p, te["label"], exact, tnr_of("all")),
                       "instructed": operating_points(p[ins], te["label"][ins], exact[ins], tnr_of("instructed"))},
              "test per event": {e: operating_points(p[te["event"] == i], te["label"][te["event"] == i],
                                                     exact[te["event"] == i], tnr_of(e))
                                 for i, e in enumerate(events) if 0 < te["label"][te["event"] == i].mean() < 1},
              "coi": coi}
    out = Path(args.out or f"docs/results/next_event_{'frame_only' if args.frame_only else 'ceiling'}.json")
    out.write_text(json.dumps(result, indent=1) + "\n")
    out.with_suffix(".md").write_text(markdown(result))
    for part in ("all", "instructed"):
        r = result["test"][part]
        print(f"test {part}: n {r['n']:,}, AUC {r['auc']:.3f}; best TNR at TPR ≥ 0.8: {r['best TNR at TPR >= 0.8']:.3f}; "
              f"best TPR at TNR ≥ 0.9: {r['best TPR at TNR >= 0.9']:.3f} (exact count "
              f"{r['best TPR at TNR >= 0.9 (exact count)']:.3f}); both: {r['both reached']}")
    print(f"wrote {out} and {out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
