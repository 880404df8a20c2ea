"""The PolicyNet's goal-reaching curve: from held-out states, give it the true frame Δ steps
ahead and count how often it reaches a matching state within 2Δ steps.

    python -m coi_training.goal_reaching --weights models/weights

A held-out state is step t of a test-split episode, rebuilt by replaying the recorded actions
from the seed (Crafter is deterministic here; a replay whose frame differs from the recording
is dropped and counted). *Matching* means: the player within 1 tile (Chebyshev) of its
position at t+Δ and the same non-vital inventory (items, tools; health/food/drink/energy
ignored). The same rollouts run with no goal (zero embedding) as the chance level, and with
several guidance scales. Writes JSON and a PNG chart.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import torch

from .data import PlayData, default_play_root, load_episode_arrays
from .goals import load_policy_net
from .policy_net import guided_logits
from .tiles import GRID, ITEMS, WORLD_ROWS

VITALS = 4  # health, food, drink, energy come first in Crafter's inventory order


def bridge_module():
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "env-bridge" / "python"))
    import coi_crafter

    return coi_crafter


def make_bridge(mod, rules):
    return mod.Bridge(tuple(rules["world_size"]), rules["episode_length"], rules["peaceful"], rules["survival_loss"],
                      rules["constant_daylight"], rules.get("start_inventory", {}))


def replay(mod, root: Path, episode, t: int):
    """(bridge at step ``t`` of a recorded episode, its frame, the episode's arrays), rebuilt by
    replaying the recorded actions from the seed; None when the frame differs from the recording."""
    arrays = load_episode_arrays(root / episode.path, ("frame", "action", "player_pos", "inventory"))
    bridge = make_bridge(mod, episode.rules)
    obs = bridge.reset(episode.seed)
    for a in arrays["action"][:t]:
        obs, _, _ = bridge.step(int(a))
    if not np.array_equal(obs, arrays["frame"][t]):
        return None
    return bridge, obs, arrays


def state_of(bridge):
    s = bridge.state()
    return (s[0], s[1]), np.asarray(s[6])


@torch.no_grad()
def rollout(net, bridge, obs, goal_emb, budget, target_pos, target_inv, scale, rng, greedy=False, prev=None,
            met=None):
    """Steps the policy up to ``budget`` times (sampling its actions, or the most likely with
    ``greedy``); True as soon as the state matches. ``prev``: the frame before ``obs``, for a
    policy that also sees the last frame. ``met`` (a set), if given, collects which half of the
    match some step met: "position", "inventory"."""
    prev = obs if prev is None else prev
    for _ in range(budget):
        seen = np.concatenate([obs, prev], axis=-1) if net.cfg.history else obs
        logits = guided_logits(net, torch.from_numpy(seen[None].copy()), goal_emb, scale)[0]
        if greedy:
            action = int(logits.argmax())
        else:
            p = torch.softmax(logits, 0).numpy().astype(np.float64)
            action = int(rng.choice(len(p), p=p / p.sum()))
        prev = obs
        obs, done, _dead = bridge.step(action)
        pos, inv = state_of(bridge)
        near = max(abs(pos[0] - target_pos[0]), abs(pos[1] - target_pos[1])) <= 1
        same = np.array_equal(inv[VITALS:], target_inv[VITALS:])
        if met is not None:
            met.update(name for name, ok in (("position", near), ("inventory", same)) if ok)
        if near and same:
            return True
        if done:
            return False
    return False


def goal_kind(arrays, t: int, dl: int) -> tuple[bool, bool, str]:
    """(the non-vital inventory differs at t+Δ, the player's position at t+Δ lies inside the
    current frame's 9×7 world view, centred on the player, the change in words: `change_name`)."""
    inv = arrays["inventory"]
    dx, dy = (np.asarray(arrays["player_pos"][t + dl], np.int64) - np.asarray(arrays["player_pos"][t], np.int64))
    in_view = abs(dx) <= GRID // 2 and abs(dy) <= WORLD_ROWS // 2
    change = change_name(np.asarray(inv[t + dl][VITALS:], np.int64) - np.asarray(inv[t][VITALS:], np.int64))
    return (bool(change), bool(in_view), change)


def change_name(diff: np.ndarray) -> str:
    """The non-vital inventory change ``diff`` (counts at t+Δ minus at t, from the first
    non-vital item) in words: "wood +", "stone −", "wood, stone → wood_pickaxe"; "" for none."""
    got = [ITEMS[VITALS + i] for i in np.flatnonzero(diff > 0)]
    lost = [ITEMS[VITALS + i] for i in np.flatnonzero(diff < 0)]
    if got and lost:
        return f"{', '.join(lost)} → {', '.join(got)}"
    return f"{', '.join(got)} +" if got else f"{', '.join(lost)} −" if lost else ""


def breakdown(kinds, deltas) -> dict:
    """Success rate and count per Δ and kind of goal; for the goals whose inventory changes,
    also per change, and which half of the match the misses met (the position within 1 tile,
    the inventory, neither)."""
    out = {}
    for dl in deltas:
        rows = [k for k in kinds if k[0] == dl]
        per = {}
        for label, pick in (("inventory changes", lambda k: k[1]), ("inventory same", lambda k: not k[1]),
                            ("goal in view", lambda k: k[2]), ("goal out of view", lambda k: not k[2])):
            hits = [k[4] for k in rows if pick(k)]
            per[label] = {"n": len(hits), "reached": float(np.mean(hits)) if hits else float("nan")}
        changes = {name: {"n": 0, "reached": 0} for name in sorted({k[3] for k in rows if k[1]})}
        for k in rows:
            if k[1]:
                changes[k[3]]["n"] += 1
                changes[k[3]]["reached"] += int(k[4])
        misses = [k[5] for k in rows if k[1] and not k[4]]
        out[str(dl)] = {"kinds": per, "changes": changes,
                        "misses of inventory changes": {
                            "n": len(misses),
                            "position only": sum("position" in m and "inventory" not in m for m in misses),
                            "inventory only": sum("inventory" in m and "position" not in m for m in misses),
                            "both, never at once": sum("position" in m and "inventory" in m for m in misses),
                            "neither": sum(not m for m in misses)}}
    return out


def breakdown_lines(table: dict) -> list[str]:
    if not table:
        return []
    labels = list(next(iter(table.values()))["kinds"])
    lines = ["main curve by kind of goal (reached, n):", "Δ    " + " | ".join(f"{lab:>20}" for lab in labels)]
    for dl, per in table.items():
        kinds = per["kinds"]
        lines.append(f"{dl:<4} " + " | ".join(f"{kinds[lab]['reached']:>13.2f} ({kinds[lab]['n']:>3})" for lab in labels))
    lines.append("goals whose inventory changes, per change (reached / n), and what their misses met:")
    for dl, per in table.items():
        changes = ", ".join(f"{name} {c['reached']}/{c['n']}" for name, c in per["changes"].items())
        misses = per["misses of inventory changes"]
        lines.append(f"{dl:<4} {changes}; misses: " + ", ".join(f"{k} {v}" for k, v in misses.items()))
    return lines


def wilson95(hits, n):
    """95% Wilson score interval of a success rate (well-behaved near 0 and 1)."""
    if n == 0:
        return [float("nan"), float("nan")]
    z, p = 1.96, hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return [round(float(centre - half), 3), round(float(centre + half), 3)]


def chart(result, path):
    """Success rate against Δ (x spaced by value), one line per condition, with the 95%
    interval drawn as whiskers."""
    from PIL import Image, ImageDraw

    w, h, m = 720, 400, 56
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    deltas = result["deltas"]
    lo, hi = min(deltas), max(deltas)
    x = lambda dl: m + (dl - lo) * (w - 2 * m) / max(hi - lo, 1)
    y = lambda v: h - m - v * (h - 2 * m)
    d.line([(m, h - m), (w - m, h - m)], fill="black")
    d.line([(m, m), (m, h - m)], fill="black")
    for dl in deltas:
        d.text((x(dl) - 6, h - m + 6), str(dl), fill="black")
    d.text((w // 2 - 60, h - m + 22), "d: goal frame d steps ahead", fill="black")
    for v in (0, 0.25, 0.5, 0.75, 1.0):
        d.text((12, y(v) - 6), f"{v:.2f}", fill="black")
        d.line([(m - 4, y(v)), (m, y(v))], fill="black")
    colors = ["green", "blue", "purple", "orange", "brown"]
    for ci, (name, curve) in enumerate(result["curves"].items()):
        color = "gray" if name == "no goal" else colors[ci % len(colors)]
        offset = (ci - len(result["curves"]) / 2) * 2  # keep whiskers apart
        d.line([(x(dl) + offset, y(curve[str(dl)])) for dl in deltas], fill=color, width=2)
        for dl in deltas:
            a, b = result.get("ci95", {}).get(name, {}).get(str(dl), (None, None))
            if a is not None:
                d.line([(x(dl) + offset, y(a)), (x(dl) + offset, y(b))], fill=color, width=1)
        d.text((w - m - 130, m + 14 * ci), name, fill=color)
    n = result["trials_per_point"][str(deltas[0])]
    d.text((m, 14), f"goal reached within 2d steps (true future frame as goal), {n} starts per point,"
                    " 95% intervals", fill="black")
    img.save(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--weights", default="models/weights")
    ap.add_argument("--split", default="test")
    ap.add_argument("--starts", type=int, default=40, help="held-out start states")
    ap.add_argument("--deltas", default="2,4,6,8,10,15,20,30,40")
    ap.add_argument("--scales", default="1,3,6", help="guidance scales (the first is also the main curve)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--greedy", action="store_true", help="also the most likely action at each scale")
    ap.add_argument("--breakdown", action="store_true",
                    help="also the main curve's success by kind of goal: the non-vital inventory changes or not, "
                         "the goal position in the current view or not")
    ap.add_argument("--out", default="runs/goal_reaching")
    ap.add_argument("--replot", metavar="JSON", help="only redraw the chart of an earlier run's JSON")
    args = ap.parse_args()
    if args.replot:
        chart(json.loads(Path(args.replot).read_text()), Path(args.replot).with_suffix(".png"))
        return
    torch.set_num_threads(2)
    started = time.perf_counter()
    deltas = [int(v) for v in args.deltas.split(",")]
    scales = [float(v) for v in args.scales.split(",")]
    data = PlayData(args.data)
    net = load_policy_net(Path(args.weights) / "policy_net.safetensors")
    mod = bridge_module()
    # Starts come from their own stream, so every network is measured on the same starts
    # (rollouts draw a policy-dependent number of samples).
    rng = np.random.default_rng(args.seed)
    episodes = [e for e in data.episodes(args.split) if e.steps > max(deltas) + 2]
    counts = {f"guidance {s:g}": {d: [0, 0] for d in deltas} for s in scales}
    if args.greedy:
        counts |= {f"greedy {s:g}": {d: [0, 0] for d in deltas} for s in scales}
    counts["no goal"] = {d: [0, 0] for d in deltas}
    dropped = 0
    kinds = []  # (Δ, inventory changes, goal position in view, which items change, reached, halves met)
    for n in range(args.starts):
        e = episodes[rng.integers(len(episodes))]
        t = int(rng.integers(0, e.steps - max(deltas) - 1))
        replayed = replay(mod, data.root, e, t)
        if replayed is None:
            dropped += 1
            continue
        bridge, obs, arrays = replayed
        for dl in deltas:
            goal_frame = torch.from_numpy(arrays["frame"][t + dl][None].copy())
            emb = net.embed_goal(goal_frame)
            target = (arrays["player_pos"][t + dl], arrays["inventory"][t + dl])
            runs = [(f"guidance {s:g}", emb, s, False) for s in scales]
            runs += [(f"greedy {s:g}", emb, s, True) for s in scales] if args.greedy else []
            runs += [("no goal", torch.zeros_like(emb), 1.0, False)]
            for name, g, s, greedy in runs:
                act_rng = np.random.default_rng([args.seed, n, dl, zlib.crc32(name.encode())])
                met = set()
                ok = rollout(net, bridge.fork(), obs, g, 2 * dl, target[0], target[1], s, act_rng, greedy,
                             prev=arrays["frame"][max(t - 1, 0)], met=met)
                counts[name][dl][0] += int(ok)
                counts[name][dl][1] += 1
                if name == runs[0][0]:
                    kinds.append((dl, *goal_kind(arrays, t, dl), ok, met))
        print(f"goal_reaching: {n + 1}/{args.starts} starts, {time.perf_counter() - started:.0f} s", file=sys.stderr)
    curves = {name: {str(d): (c[0] / c[1] if c[1] else float("nan")) for d, c in per.items()} for name, per in counts.items()}
    ci95 = {name: {str(d): wilson95(*c) for d, c in per.items()} for name, per in counts.items()}
    means = {name: float(np.mean([c[str(d)] for d in deltas])) for name, c in curves.items()}
    result = {"deltas": deltas, "curves": curves, "ci95": ci95, "mean_over_deltas": means,
              "starts": args.starts, "dropped_replays": dropped,
              "trials_per_point": {str(d): counts["no goal"][d][1] for d in deltas},
              "wall_s": round(time.perf_counter() - started, 1), "split": args.split}
    if args.breakdown:
        result["breakdown"] = breakdown(kinds, deltas)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "goal_reaching.json").write_text(json.dumps(result, indent=2) + "\n")
    chart(result, out / "goal_reaching.png")
    print("Δ      " + " ".join(f"{d:>5}" for d in deltas))
    for name, c in curves.items():
        print(f"{name:<14}" + " ".join(f"{c[str(d)]:5.2f}" for d in deltas) + f"   mean {means[name]:.3f}")
    for line in breakdown_lines(result.get("breakdown", {})):
        print(line)
    print(f"goal_reaching: {dropped} replays dropped; results in {out}")


if __name__ == "__main__":
    main()
