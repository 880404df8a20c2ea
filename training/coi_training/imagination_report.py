"""How good are the imaginations? Chooses the decoding on validation, reports on test.

    python -m coi_training.imagination_report select   # validation: decoding → imaginator.json
    python -m coi_training.imagination_report report   # test: docs/results/imagination.{md,json,png}
    python -m coi_training.imagination_report card     # imagination.md and imaginator.md again from the JSONs

``select`` tries text guidance and the count-change threshold on the validation split and writes
the best (mean of the changed / unchanged next-event accuracies) into the card as ``decoding``;
``report`` measures that decoding on the test split, with train and held-out phrasings, next to
copying the current frame, and draws a contact sheet (frame | imagination | true sub-goal).
``card`` rewrites ``imagination.md`` and the model card from the report's JSON and the ceilings'
(`coi_training.next_event_ceiling`, which reads the report: run it between ``report`` and ``card``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import zlib
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from .data import PlayData, default_play_root
from .imagination_data import Phrasings, copy_quality, load_triplets, quality
from .imaginator import Imaginator, ImaginatorConfig, imagine
from .tiles import WORLD_TILES, Tokenizer

REPO = Path(__file__).resolve().parents[2]


def load_net(weights: Path) -> tuple[Imaginator, dict]:
    card = json.loads((weights / "imaginator.json").read_text())
    net = Imaginator(ImaginatorConfig(**card["config"]))
    net.load_state_dict({k: v.float() for k, v in load_file(str(weights / "imaginator.safetensors")).items()})
    return net.eval(), card


def run(net, tok, trip, text, how: dict, batch: int = 512, paint: bool = True) -> dict[str, np.ndarray]:
    counts = tok.read_inventory(trip.cur)
    parts = [imagine(net, trip.cur[i : i + batch], text[i : i + batch], trip.k[i : i + batch], how["steps"],
                     how["text_scale"], how["image_scale"], how.get("change_threshold"), counts[i : i + batch],
                     paint=paint)
             for i in range(0, len(trip), batch)]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def score(q: dict) -> float:
    return 0.5 * (q["next_event_changed"] + q["next_event_unchanged"])


def select(args) -> None:
    data = PlayData(args.data)
    weights = Path(args.weights)
    tok = Tokenizer.load(weights / "tiles.safetensors")
    net, card = load_net(weights)
    phr = Phrasings(data, weights, states=net.cfg.text_conditioning == "goal_queries")
    val = load_triplets(data, "validation")
    # Chosen where the expert followed the instruction, imagined as instructed (the runtime's case),
    # and never on a family the net was trained without.
    held = [data.event_names.index(e) for e in card.get("held_out_events", [])]
    rows = np.flatnonzero(val.instructed & ~np.isin(val.event, held))
    val = val.take(np.random.default_rng(2).permutation(rows)[: args.size])
    text = phr.emb[phr.draw(val.event, np.random.default_rng(0))]
    grid = [{"steps": 4, "text_scale": ts, "image_scale": 1.0, "change_threshold": t}
            for ts, t in itertools.product((1.0, 2.0), (None, 0.5, 0.7, 0.8, 0.85, 0.9))]
    rows = []

    # The score reads only the motion head (the imagined counts), so the painter is not run:
    # unmasking rounds and image guidance cannot move it and stay at 4 rounds and 1.0.
    for how in grid:
        r = run(net, tok, val, text, how, paint=False)
        q = quality(tok, val, r["world"], r["shift"], r["inventory"], data.event_names)
        rows.append((score(q), how, q))
        print(f"{how}: score {score(q):.4f} changed {q['next_event_changed']:.3f} unchanged "
              f"{q['next_event_unchanged']:.3f} shift {q['shift_accuracy']:.3f}", file=sys.stderr)
    best = max(rows, key=lambda r: r[0])
    card["decoding"] = best[1]
    card["decoding_selection"] = {
        "split": "validation", "triplets": len(val), "subset": "instructed",
        "tried": [{**h, "score": round(s, 4), "next_event_changed": round(q["next_event_changed"], 4),
                   "next_event_unchanged": round(q["next_event_unchanged"], 4)} for s, h, q in rows]}
    (weights / "imaginator.json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"selected {best[1]} (validation score {best[0]:.4f})", file=sys.stderr)


def contact_sheet(tok: Tokenizer, trip, imagined_tokens: np.ndarray, texts: list[str], path: Path) -> None:
    from PIL import Image, ImageDraw

    scale, gap, label = 2, 6, 14
    side = 64 * scale
    n = len(trip)
    sheet = Image.new("RGB", (3 * side + 4 * gap, n * (side + label + gap) + gap), (32, 32, 32))
    draw = ImageDraw.Draw(sheet)
    for i in range(n):
        y = gap + i * (side + label + gap)
        frames = [tok.decode(trip.cur[i : i + 1])[0], tok.decode(imagined_tokens[i : i + 1])[0],
                  tok.decode(trip.goal[i : i + 1])[0]]
        draw.text((gap, y), f"{texts[i]!r}  k={int(trip.k[i])}", fill=(230, 230, 230))
        for c, f in enumerate(frames):
            img = Image.fromarray(f).resize((side, side), Image.NEAREST)
            sheet.paste(img, (gap + c * (side + gap), y + label))
    sheet.save(path)


@torch.no_grad()
def goal_reaching(data: PlayData, tok: Tokenizer, trip, imaginations: dict, weights: Path, starts: int,
                  seed: int, goal_maps: dict | None = None) -> dict:
    """The PolicyNet's closed-loop reach of the *true* sub-goal state within 2k steps (the
    goal_reaching criterion) when its goal is the true sub-goal frame, an imagination, or none.
    ``imaginations``: name → (row of ``trip``, the observation's lighting mode) → lit frame;
    ``goal_maps``: name → row of ``trip`` → a goal map [1, goal_dim] given as it is (a Goal
    Generator's). ``trip`` needs ``episode``, ``obs_step`` and ``k``."""
    from .goal_reaching import bridge_module, replay, rollout, wilson95
    from .goals import load_policy_net

    net = load_policy_net(weights / "policy_net.safetensors")
    mod = bridge_module()
    rng = np.random.default_rng(seed)
    goal_maps = goal_maps or {}
    counts = {"true sub-goal": [0, 0], **{name: [0, 0] for name in (*imaginations, *goal_maps)}, "no goal": [0, 0]}
    dropped = 0
    for n, row in enumerate(rng.choice(len(trip.k), size=min(starts, len(trip.k)), replace=False)):
        e = data.episode_list[int(trip.episode[row])]
        t, k = int(trip.obs_step[row]), int(trip.k[row])
        replayed = replay(mod, data.root, e, t)
        if replayed is None:
            dropped += 1
            continue
        bridge, obs, arrays = replayed
        _, mode = tok.encode_frame(obs)
        frames = {"true sub-goal": arrays["frame"][t + k], **{name: f(row, mode) for name, f in imaginations.items()}}
        target = (arrays["player_pos"][t + k], arrays["inventory"][t + k])
        for name in counts:
            if name == "no goal":
                emb = torch.zeros_like(net.embed_goal(torch.from_numpy(frames["true sub-goal"][None].copy())))
            elif name in goal_maps:
                emb = goal_maps[name](row)
            else:
                emb = net.embed_goal(torch.from_numpy(frames[name][None].copy()))
            act_rng = np.random.default_rng([seed, n, zlib.crc32(name.encode())])
            ok = rollout(net, bridge.fork(), obs, emb, 2 * k, target[0], target[1], 1.0, act_rng)
            counts[name][0] += int(ok)
            counts[name][1] += 1
        print(f"\rgoal reaching: {n + 1}/{starts} starts", end="", file=sys.stderr)
    print(file=sys.stderr)
    return {name: {"reached": c[0] / max(c[1], 1), "ci95": wilson95(*c), "starts": c[1]} for name, c in counts.items()} | {
        "dropped_replays": dropped}


def report(args) -> None:
    data = PlayData(args.data)
    weights = Path(args.weights)
    tok = Tokenizer.load(weights / "tiles.safetensors")
    net, card = load_net(weights)
    how = card.get("decoding", {"steps": 4, "text_scale": 1.0, "image_scale": 1.0})
    phr = Phrasings(data, weights, states=net.cfg.text_conditioning == "goal_queries")
    test = load_triplets(data, args.split)
    instructed = np.flatnonzero(test.instructed)
    out: dict = {"split": args.split, "triplets": len(test), "instructed_triplets": int(len(instructed)),
                 "decoding": how, "copy": copy_quality(tok, test, data.event_names),
                 "instructed": {"copy": copy_quality(tok, test.take(instructed), data.event_names)}}
    for name, held in (("coi", False), ("coi_held_out_phrasings", True)):
        text = phr.emb[phr.draw(test.event, np.random.default_rng(0), held_out=held)]
        r = run(net, tok, test, text, how)
        out[name] = quality(tok, test, r["world"], r["shift"], r["inventory"], data.event_names)
        out["instructed"][name] = quality(tok, test.take(instructed), r["world"][instructed], r["shift"][instructed],
                                          r["inventory"][instructed], data.event_names)
        if not held:
            imagined = tok.draw_inventory(np.concatenate([r["world"], test.cur[:, WORLD_TILES:]], 1), r["inventory"])
            text_rows = phr.draw(test.event, np.random.default_rng(0))
    # The PolicyNet follows imaginations where an instructed agent would be: instructed triplets.
    out["goal_reaching"] = goal_reaching(
        data, tok, test.take(instructed),
        {"imagination": lambda i, mode: tok.decode(imagined[instructed[i] : instructed[i] + 1], mode)[0]},
        weights, args.starts, 0)
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "imagination.json").write_text(json.dumps(out, indent=2) + "\n")
    # Contact sheet: two triplets per event, one whose count changes where the event has an item.
    rng = np.random.default_rng(4)
    pick = []
    for e in np.unique(test.event):
        rows = np.flatnonzero(test.event == e)
        pick += list(rng.choice(rows, size=min(2, len(rows)), replace=False))
    pick = np.array(pick)
    contact_sheet(tok, test.take(pick), imagined[pick], [phr.texts[j] for j in text_rows[pick]],
                  dest / "imagination.png")
    (dest / "imagination.md").write_text(markdown(out))
    write_card(weights, card, out, dest)
    print((dest / "imagination.md").read_text())


def ceiling_bullet(results: Path, q: dict) -> str:
    """The card's lines on what the metric allows (`coi_training.next_event_ceiling`), where both runs exist."""
    files = [results / f"next_event_{n}.json" for n in ("ceiling", "frame_only")]
    if not all(f.is_file() for f in files):
        return ""
    priv, frame = (json.loads(f.read_text())["test"] for f in files)
    unchanged = q["next_event_unchanged"]
    exact = "best TPR at TNR >= 0.9 (exact count)"
    at, at_exact = frame["all"].get("best TPR at coi's TNR"), frame["all"].get("best TPR at coi's TNR (exact count)")
    room = (f" At this Imaginator's own unchanged accuracy ({unchanged:.3f}) the frame-only classifier detects "
            f"{at:.3f} of the changes and calls {at_exact:.3f} with the right count, against its "
            f"{q['next_event_changed_detected']:.3f} and {q['next_event_changed']:.3f}."
            if at_exact is not None and "next_event_changed_detected" in q else "")
    return f"""- **What the metric allows** (`python -m coi_training.next_event_ceiling`, with and without
  `--frame-only`; `docs/results/next_event_ceiling.md`, `next_event_frame_only.md`): a classifier
  of "the instructed item's count changes within k, and to what", trained on the train split and chosen on
  validation, detects on the test split at most {priv['all']['best TPR at TNR >= 0.9']:.3f} of the changes at 0.9 of the unchanged,
  {priv['all'][exact]:.3f} with the right count (privileged: the semantic map 12 tiles around, the exact inventory, the instruction really in
  force; instructed triplets {priv['instructed']['best TPR at TNR >= 0.9']:.3f} / {priv['instructed'][exact]:.3f}), and {frame['all']['best TPR at TNR >= 0.9']:.3f} / {frame['all'][exact]:.3f} from what a frame shows: ≥ 0.8 / ≥ 0.9
  at once is out of reach of any imagination of these triplets.{room}
"""


def write_card(weights: Path, card: dict, out: dict, results: Path) -> None:
    """``imaginator.md``: what the weights are, how they were trained and chosen, what they score."""
    c, q, cp = card["config"], out["coi"], out["copy"]
    qi, ci = out["instructed"]["coi"], out["instructed"]["copy"]
    latency = card.get("latency_ms")
    # ``latency_ms`` is the imagination_latency example's output, entered into imaginator.json after a run.
    lat = (f"p50 {latency['p50']:.1f} ms, p99 {latency['p99']:.1f} ms per imagination (tokenize + imagine + decode + φ, "
           f"batch 1, one core, the decoding above; the first, with the instruction's MiniLM embedding, "
           f"{latency['first']:.1f} ms; {latency['measured']}: `{latency['command']}`): the second core could imagine "
           f"~{1000 / latency['p50']:.0f} times a second (target ≤ 150 ms)" if latency else "not measured yet")
    text = f"""# `coi` Imaginator (`imaginator.safetensors`)

Absorbing-state discrete diffusion over Crafter's tile tokens (`tiles.safetensors`, `tiles.md`): given
the current frame's 81 tokens, the instruction (all-MiniLM-L6-v2 sentence embedding → {c['text_tokens']} tokens),
the horizon k and whether the instruction is being followed (`instructed`; the runtime always says
yes), `motion` predicts where the view goes (displacement, |dx|, |dy| ≤ {c['max_shift']}) and the
sub-goal's inventory; `painter` fills the world tiles of the shifted canvas in {card.get('decoding', {}).get('steps', 4)}
unmasking rounds. Architecture: `training/coi_training/imaginator.py` = `models/src/imaginator.rs`
({card['params']:,} parameters: width {c['dim']}, {c['motion_layers']} + {c['painter_layers']} blocks,
{c['heads']} heads; stored as float16 values). Its imagined frame becomes the goal through the Goal Generator
or the identity path (the PolicyNet's φ of the imagined frame), whichever `goal_generator.md`
chose on validation (imaginator-proc's `coi` producer). The figures below are the imaginations'.

- **Data**: `{card['data']}`, {card['train_triplets']:,} Goal Drift triplets of the train split (k ∈
  {card['horizons']}), balanced by event; text, image and both dropped 5% each (guidance). Only
  {card.get('train_instructed_share', 0):.0%} of them were cut while the expert followed the
  triplet's instruction; the others are events it met on the way to something else, and say so
  through the `instructed` condition instead of teaching the net to imagine them as instructed.
- **Command**: `python -m coi_training.train_imaginator {card['command']}`
  ({card['train_wall_s'] / 60:.0f} min of step time, {card['threads']} threads, this machine).
- **Checkpoint**: step {card['selected_step']}: {card.get('checkpoint_selection', {}).get('rule', 'the best on 3,000 validation triplets (mean of the changed / unchanged next-event accuracies)')}.
- **Decoding**: {card.get('decoding')}, chosen on the validation split
  (`python -m coi_training.imagination_report select`; every setting tried is in `imaginator.json`).
- **Test split** ({out['triplets']:,} triplets, `python -m coi_training.imagination_report report`,
  details in `docs/results/imagination.md`), imagined as instructed:

  | triplets | next event, changed | unchanged | all | displacement | tiles in both views |
  |---|---|---|---|---|---|
  | all {out['triplets']:,} | {q['next_event_changed']:.3f} (copy 0) | {q['next_event_unchanged']:.3f} (copy 1) | {q['next_event']:.3f} (copy {cp['next_event']:.3f}) | {q['shift_accuracy']:.3f} (copy {cp['shift_accuracy']:.3f}) | {q['tile_accuracy']:.3f} (copy {cp['tile_accuracy']:.3f}) |
  | instructed {out['instructed_triplets']:,} | {qi['next_event_changed']:.3f} | {qi['next_event_unchanged']:.3f} | {qi['next_event']:.3f} (copy {ci['next_event']:.3f}) | {qi['shift_accuracy']:.3f} (copy {ci['shift_accuracy']:.3f}) | {qi['tile_accuracy']:.3f} (copy {ci['tile_accuracy']:.3f}) |
{ceiling_bullet(results, q)}- **Latency**: {lat}.
- **Parity**: `imaginator.golden.safetensors` (validation inputs → PyTorch's logits and imagined tokens,
  unguided and guided); `cargo test -p coi-models --test parity` checks candle against it.
"""
    (weights / "imaginator.md").write_text(text)


def markdown(out: dict) -> str:
    def cell(v):
        return "—" if v is None else f"{v:.3f}"

    rows = [f"# Imagination quality ({out['split']} split, {out['triplets']:,} Goal Drift triplets)", "",
            f"Decoding: {out['decoding']} (chosen on the validation split). Produced by "
            "`python -m coi_training.imagination_report report`.", "",
            "Strict next-event accuracy: the imagined frame's count of the instructed item (read from its "
            "inventory tiles) equals the true sub-goal's. *changed*: triplets where the true count differs "
            "from the current frame's (copying scores 0 there); *unchanged*: where it does not (copying "
            "scores 1). Shift: the imagined displacement of the view equals the true one. Tiles: world tiles "
            "visible in both frames (the player's own tile excluded) that equal the true sub-goal's. *Some change*: "
            "where the count changes, the share whose imagined count differs from the current one, right or not "
            "(what a detector of \"the count changes\" is credited with; `coi_training.next_event_ceiling`).", "",
            f"*Instructed*: the {out['instructed_triplets']:,} triplets whose observation the expert made while following "
            "the triplet's instruction. In the others the event came about while it followed another one (wood "
            "on the way to a pickaxe, water when thirsty), so the frame and the instruction cannot tell when it "
            "happens. Every imagination is made as instructed, as in the runtime.", "",
            "| triplets | | next event, changed | changed: some change | unchanged | all | shift | tiles |",
            "|---|---|---|---|---|---|---|---|"]
    for subset, src in (("all", out), ("instructed", out["instructed"])):
        for name in ("coi", "coi_held_out_phrasings", "copy"):
            q = src[name]
            rows.append(f"| {subset} | {name} | {cell(q['next_event_changed'])} | {cell(q.get('next_event_changed_detected'))} | "
                        f"{cell(q['next_event_unchanged'])} | "
                        f"{cell(q['next_event'])} | {cell(q['shift_accuracy'])} | {cell(q['tile_accuracy'])} |")
    rows += ["", "Per event, all triplets (coi with train phrasings | copy):", "",
             "| event | triplets | changed share | changed | some change | unchanged | shift | tiles | copy tiles |",
             "|---|---|---|---|---|---|---|---|---|"]
    for ev, q in out["coi"]["events"].items():
        c = out["copy"]["events"][ev]
        rows.append(f"| {ev} | {q['triplets']} | {cell(q.get('changed_share'))} | {cell(q.get('next_event_changed'))} | "
                    f"{cell(q.get('next_event_changed_detected'))} | "
                    f"{cell(q.get('next_event_unchanged'))} | {cell(q['shift_accuracy'])} | {cell(q['tile_accuracy'])} | "
                    f"{cell(c['tile_accuracy'])} |")
    g = out["goal_reaching"]
    rows += ["", f"PolicyNet goal reaching from {g['no goal']['starts']} instructed test triplets' observations (replayed in Crafter): "
             "reaching the true sub-goal's state (within 1 tile, same non-vital inventory) within 2k steps, "
             "95% Wilson intervals:", "", "| goal | reached | 95% |", "|---|---|---|"]
    for name in ("true sub-goal", "imagination", "no goal"):
        rows.append(f"| {name} | {g[name]['reached']:.3f} | {g[name]['ci95']} |")
    rows += ["", "![contact sheet](imagination.png)", "",
             "Contact sheet: frame | imagination | true sub-goal, two test triplets per event.", ""]
    return "\n".join(rows)


def report_parser(doc: str, size: int | None, size_help: str | None, starts: int,
                  modes: tuple[str, ...] = ("select", "report")) -> argparse.ArgumentParser:
    """The command line of an imagination report: ``select`` on validation, ``report`` on test
    (``--size`` only where ``size_help`` says what it sizes)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=modes)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--weights", default=str(REPO / "models/weights"))
    ap.add_argument("--out", default=str(REPO / "docs/results"))
    ap.add_argument("--split", default="test")
    if size_help:
        ap.add_argument("--size", type=int, default=size, help=size_help)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--starts", type=int, default=starts, help="report: goal-reaching start states")
    return ap


def card_only(args) -> None:
    weights, results = Path(args.weights), Path(args.out)
    card, out = json.loads((weights / "imaginator.json").read_text()), json.loads((results / "imagination.json").read_text())
    (results / "imagination.md").write_text(markdown(out))
    write_card(weights, card, out, results)
    print((weights / "imaginator.md").read_text())


def main() -> None:
    args = report_parser(__doc__, 3000, "select: validation triplets", 200, modes=("select", "report", "card")).parse_args()
    torch.set_num_threads(args.threads)
    {"select": select, "report": report, "card": card_only}[args.mode](args)


if __name__ == "__main__":
    main()
