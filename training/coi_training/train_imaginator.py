"""Trains the `coi` Imaginator on Goal Drift triplets (train split), selected on validation.

    python -m coi_training.train_imaginator [--steps 6000] [--export models/weights]

Needs ``coi_training.tokenize_play`` first (the token caches and ``tiles.safetensors``).
Batches are balanced by event; each triplet says whether the expert followed its instruction at
the observation (the ``instructed`` condition). Every ``--validate-every`` steps the strict
next-event accuracy is measured on a fixed validation sample of instructed triplets, imagined as
instructed (the runtime's case), and on one of all triplets; the best checkpoint (mean of the changed / unchanged
accuracies) is kept as ``best.pt`` and exported. Checkpoints to ``<out>/checkpoint.pt`` and
resumes from it; ``log.csv`` holds the curve.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

from .data import VARIANTS, PlayData, default_play_root, default_run, display_path
from .imagination_data import Phrasings, copy_quality, load_triplets, quality
from .imaginator import Imaginator, ImaginatorConfig, imagine, shift_class, shifted_canvas
from .runlog import open_log
from .tiles import WORLD_TILES, Tokenizer

REPO = Path(__file__).resolve().parents[2]
DROP = 0.05  # text, image, both: each this share of samples (IP2P / MineDreamer)
CHANGED_WEIGHT = 4.0  # extra loss weight on sub-goal tiles that differ from the canvas
COUNT_CHANGED_WEIGHT = 8.0  # extra loss weight on inventory counts that change (rare, and the point)


def batch(trip, phr: Phrasings, rows, cfg: ImaginatorConfig, rng: np.random.Generator):
    cur, goal = trip.cur[rows], trip.goal[rows]
    shift = np.clip(trip.shift[rows], -cfg.max_shift, cfg.max_shift)
    canvas = shifted_canvas(cur, shift, cfg.unknown_id)
    text = phr.emb[phr.draw(trip.event[rows], rng)]
    u = rng.random(len(rows))
    keep_text = ~((u < DROP) | ((u >= 2 * DROP) & (u < 3 * DROP)))
    keep_image = ~((u >= DROP) & (u < 3 * DROP))
    motion_in = np.where(keep_image[:, None], cur, cfg.null_id)
    canvas = np.where(keep_image[:, None], canvas, cfg.null_id)
    ratio = np.cos(np.pi / 2 * rng.random(len(rows)))
    masked = rng.random((len(rows), WORLD_TILES)) < ratio[:, None]
    masked[np.arange(len(rows)), rng.integers(WORLD_TILES, size=len(rows))] = True
    target = goal[:, :WORLD_TILES]
    x_t = np.where(masked, cfg.mask_id, target)
    weight = masked * (1 + CHANGED_WEIGHT * (target != canvas))
    T = lambda a, dt=torch.long: torch.as_tensor(np.ascontiguousarray(a), dtype=dt)  # noqa: E731
    inv_weight = 1 + COUNT_CHANGED_WEIGHT * (trip.goal_inventory[rows] != trip.cur_inventory[rows])
    return dict(motion_in=T(motion_in), text=T(text, torch.float32), keep_text=T(keep_text, torch.bool),
                k=T(trip.k[rows]), instructed=T(trip.instructed[rows]), inv_weight=T(inv_weight, torch.float32),
                shift=T(shift_class(shift, cfg.max_shift)), inventory=T(trip.goal_inventory[rows]),
                x_t=T(x_t), canvas=T(canvas), target=T(target), weight=T(weight, torch.float32))


def losses(net: Imaginator, b: dict, with_painter: bool = True) -> dict:
    """The painter's masked-token loss (0 without ``with_painter``: the painter untouched), the
    shift's and the inventory's."""
    shift_logits, inv_logits = net.motion(b["motion_in"], b["text"], b["keep_text"], b["k"], b["instructed"])
    paint = torch.zeros(())
    if with_painter:
        logits = net.painter(b["x_t"], b["canvas"], b["text"], b["keep_text"], b["k"], b["instructed"])
        ce = F.cross_entropy(logits.flatten(0, 1), b["target"].flatten(), reduction="none").view_as(b["weight"])
        paint = (ce * b["weight"]).sum() / b["weight"].sum()
    shift = F.cross_entropy(shift_logits, b["shift"])
    inv_ce = F.cross_entropy(inv_logits.flatten(0, 1), b["inventory"].flatten(), reduction="none")
    inv = (inv_ce * b["inv_weight"].flatten()).sum() / b["inv_weight"].sum()
    return {"loss": paint + shift + inv, "paint": paint, "shift": shift, "inventory": inv}


def evaluate(net: Imaginator, tok: Tokenizer, trip, phr: Phrasings, names, rng_seed: int, held_out=False,
             steps=4, text_scale=1.0, image_scale=1.0, batch_size=512) -> dict:
    net.eval()
    text = phr.emb[phr.draw(trip.event, np.random.default_rng(rng_seed), held_out)]
    parts = [imagine(net, trip.cur[i : i + batch_size], text[i : i + batch_size], trip.k[i : i + batch_size], steps,
                     text_scale, image_scale)
             for i in range(0, len(trip), batch_size)]
    net.train()
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    q = quality(tok, trip, out["world"], out["shift"], out["inventory"], names)
    return q


def score(q: dict) -> float:
    return 0.5 * (q["next_event_changed"] + q["next_event_unchanged"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--out", default=default_run("imaginator"))
    ap.add_argument("--weights", default=str(REPO / "models/weights"), help="tiles + instruction embeddings")
    ap.add_argument("--export", default=str(REPO / "models/weights"))
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=6e-4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dim", type=int, default=ImaginatorConfig.dim)
    ap.add_argument("--motion-layers", type=int, default=ImaginatorConfig.motion_layers)
    ap.add_argument("--painter-layers", type=int, default=ImaginatorConfig.painter_layers)
    ap.add_argument("--validate-every", type=int, default=500)
    ap.add_argument("--checkpoint-every", type=int, default=250)
    ap.add_argument("--val-size", type=int, default=3000)
    ap.add_argument("--variant", default="goal_drift", choices=tuple(VARIANTS),
                    help="the Goal Drift variant of the training triplets (the paper's Table 3 ablation); "
                         "validation always uses goal_drift's, the target the runtime meets")
    ap.add_argument("--text-conditioning", default="sentence", choices=("sentence", "goal_queries"),
                    help="the instruction as its projected sentence embedding, or learned goal queries over its token states")
    ap.add_argument("--hold-out-event", action="append", default=[], metavar="EVENT",
                    help="train and choose without this event's triplets (and so its phrasings): a family held out")
    ap.add_argument("--init", help="start from these weights (an imaginator.safetensors of the same config)")
    ap.add_argument("--motion-only", action="store_true",
                    help="train `motion` alone (shift and inventory); the painter keeps --init's weights")
    ap.add_argument("--export-only", action="store_true")
    args = ap.parse_args()
    if args.motion_only and not args.init:
        sys.exit("train_imaginator: --motion-only needs --init (the painter's weights)")

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = PlayData(args.data)
    tok = Tokenizer.load(Path(args.weights) / "tiles.safetensors")
    cfg = ImaginatorConfig(codes=tok.size, dim=args.dim, mlp=4 * args.dim, motion_layers=args.motion_layers,
                           painter_layers=args.painter_layers, text_conditioning=args.text_conditioning)
    phr = Phrasings(data, args.weights, states=args.text_conditioning == "goal_queries")
    unknown = set(args.hold_out_event) - set(data.event_names)
    if unknown:
        sys.exit(f"train_imaginator: no event {sorted(unknown)} (events: {data.event_names})")
    held = np.array([data.event_names.index(e) for e in args.hold_out_event], np.int64)
    train = load_triplets(data, "train", args.variant)
    val_all = load_triplets(data, "validation")
    train = train.take(np.flatnonzero(~np.isin(train.event, held)))
    val_all = val_all.take(np.flatnonzero(~np.isin(val_all.event, held)))
    val = val_all.take(np.random.default_rng(1).permutation(len(val_all))[: args.val_size])
    # Chosen on: validation triplets where the expert followed the instruction, imagined as
    # instructed (the runtime's case); `val` (all triplets) is reported beside it.
    val_instructed = val_all.take(np.random.default_rng(1).permutation(np.flatnonzero(val_all.instructed))[: args.val_size])
    # Balanced by event: each event is drawn equally often.
    counts = np.bincount(train.event)
    weight = 1.0 / counts[train.event]
    weight /= weight.sum()
    net = Imaginator(cfg)
    if args.init:
        net.load_state_dict({k: v.float() for k, v in load_file(args.init).items()})
    trained = net.motion.parameters() if args.motion_only else net.parameters()
    opt = torch.optim.AdamW(trained, lr=args.lr, weight_decay=1e-4, betas=(0.9, 0.98))
    step, wall, best = 0, 0.0, -1.0
    ckpt, best_path = out / "checkpoint.pt", out / "best.pt"
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        if state["config"] != cfg.to_dict():
            sys.exit(f"train_imaginator: {ckpt} was trained with {state['config']}, not {cfg.to_dict()}")
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        step, wall, best = state["step"], state["wall"], state["best"]
        print(f"train_imaginator: resumed at step {step}", file=sys.stderr)
    params = sum(p.numel() for p in net.parameters())
    print(f"train_imaginator: {params:,} parameters, {len(train):,} train triplets, {len(val)} validation",
          file=sys.stderr)
    header = ["step", "loss", "paint", "shift", "inventory", "samples_per_s", "val_next_event_changed",
              "val_next_event_unchanged", "val_shift", "val_tiles", "val_all_next_event_changed",
              "val_all_next_event_unchanged", "wall_s"]
    if not args.export_only:
        log, writer = open_log(out / "log.csv", header, step)
    sched = lambda s: min(1.0, s / 300) * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(s, args.steps) / args.steps)))  # noqa: E731
    while step < args.steps and not args.export_only:
        t0 = time.perf_counter()
        rng = np.random.default_rng([args.seed, step])
        rows = rng.choice(len(train), size=args.batch, p=weight)
        for g in opt.param_groups:
            g["lr"] = args.lr * sched(step)
        ls = losses(net, batch(train, phr, rows, cfg, rng), with_painter=not args.motion_only)
        opt.zero_grad(set_to_none=True)
        ls["loss"].backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        step += 1
        dt = time.perf_counter() - t0
        wall += dt
        q = q_all = None
        if step % args.validate_every == 0 or step == args.steps:
            q = evaluate(net, tok, val_instructed, phr, data.event_names, 0)
            q_all = evaluate(net, tok, val, phr, data.event_names, 0)
            if score(q) > best:
                best = score(q)
                torch.save({"model": net.state_dict(), "step": step, "validation": q, "config": cfg.to_dict()},
                           best_path)
        if step % 10 == 0 or q:
            writer.writerow([step, *(f"{ls[k].item():.4f}" for k in ("loss", "paint", "shift", "inventory")),
                             f"{args.batch / dt:.0f}",
                             *((f"{q['next_event_changed']:.4f}", f"{q['next_event_unchanged']:.4f}",
                                f"{q['shift_accuracy']:.4f}", f"{q['tile_accuracy']:.4f}",
                                f"{q_all['next_event_changed']:.4f}", f"{q_all['next_event_unchanged']:.4f}")
                               if q else ("",) * 6),
                             f"{wall:.1f}"])
            log.flush()
            msg = (f"step {step}/{args.steps} loss {ls['loss'].item():.3f} (paint {ls['paint'].item():.3f} "
                   f"shift {ls['shift'].item():.3f} inv {ls['inventory'].item():.3f}) {args.batch / dt:.0f}/s "
                   f"ETA {(args.steps - step) * wall / step / 60:.1f} min")
            if q:
                msg += (f" | val (instructed) next-event changed {q['next_event_changed']:.3f} unchanged "
                        f"{q['next_event_unchanged']:.3f} shift {q['shift_accuracy']:.3f} tiles {q['tile_accuracy']:.3f}"
                        f" | all {q_all['next_event_changed']:.3f} / {q_all['next_event_unchanged']:.3f}")
            print(msg, file=sys.stderr, flush=True)
        if step % args.checkpoint_every == 0 or step == args.steps:
            tmp = ckpt.with_suffix(".tmp")
            torch.save({"model": net.state_dict(), "opt": opt.state_dict(), "step": step, "wall": wall,
                        "best": best, "config": cfg.to_dict()}, tmp)
            os.replace(tmp, ckpt)
    state = torch.load(best_path, weights_only=False)
    net.load_state_dict(state["model"])
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(p.half().float())
    meta = {"command": (f"--steps {args.steps} --batch {args.batch} --lr {args.lr} --dim {args.dim} "
                        f"--motion-layers {args.motion_layers} --painter-layers {args.painter_layers} "
                        f"--seed {args.seed}" + (f" --variant {args.variant}" if args.variant != "goal_drift" else "")
                        + (f" --validate-every {args.validate_every}" if args.validate_every != 500 else "")
                        + (f" --val-size {args.val_size}" if args.val_size != 3000 else "")
                        + (f" --text-conditioning {args.text_conditioning}" if args.text_conditioning != "sentence" else "")
                        + "".join(f" --hold-out-event {e}" for e in args.hold_out_event)
                        + (f" --init {display_path(args.init)}" if args.init else "")
                        + (" --motion-only" if args.motion_only else "")),
            "variant": args.variant, "held_out_events": args.hold_out_event,
            "selected_step": state["step"], "steps": args.steps, "train_wall_s": round(wall, 1), "params": params,
            "threads": args.threads, "data": display_path(args.data), "train_triplets": len(train),
            "horizons": [int(train.k.min()), int(train.k.max())],
            "train_instructed_share": round(float(train.instructed.mean()), 4),
            "checkpoint_selection": {
                "split": "validation",
                "rule": (f"the best of the checkpoints every {args.validate_every} steps by the mean of the changed / "
                         f"unchanged next-event accuracies on {len(val_instructed):,} instructed validation "
                         "triplets (plain argmax decoding)")},
            "validation": evaluate(net, tok, val_instructed, phr, data.event_names, 0),
            "validation_copy": copy_quality(tok, val_instructed, data.event_names),
            "validation_all": evaluate(net, tok, val, phr, data.event_names, 0),
            "validation_all_copy": copy_quality(tok, val, data.event_names)}
    Path(args.export).mkdir(parents=True, exist_ok=True)
    export(net, Path(args.export), meta, val, phr, tok)
    print(f"train_imaginator: exported step {state['step']} to {args.export}", file=sys.stderr)


def export(net: Imaginator, out_dir: Path, meta: dict, val, phr: Phrasings, tok: Tokenizer) -> None:
    tensors = {k: v.detach().half().contiguous() for k, v in net.state_dict().items()}
    save_file(tensors, str(out_dir / "imaginator.safetensors"))
    (out_dir / "imaginator.json").write_text(json.dumps({"config": net.cfg.to_dict(), **meta}, indent=2) + "\n")
    # Golden vectors: validation inputs → PyTorch's logits of both nets and the imagined tokens.
    rows = np.arange(6)
    text_rows = phr.draw(val.event[rows], np.random.default_rng(5))
    text = phr.emb[text_rows]
    cur, k = val.cur[rows], val.k[rows]
    net.eval()
    with torch.no_grad():
        yes = torch.ones(len(rows), dtype=torch.bool)
        cur_t, text_t, k_t = torch.as_tensor(cur), torch.as_tensor(text), torch.as_tensor(k)
        ins = torch.as_tensor([True, False, True, True, False, True])  # both rows of `instructed`
        shift_logits, inv_logits = net.motion(cur_t, text_t, yes, k_t, ins)
        canvas = torch.as_tensor(shifted_canvas(cur, np.clip(val.shift[rows], -8, 8), net.cfg.unknown_id))
        x_t = torch.full_like(canvas, net.cfg.mask_id)
        x_t[:, ::3] = torch.as_tensor(val.goal[rows, :WORLD_TILES:3])
        paint = net.painter(x_t, canvas, text_t, yes, k_t, ins)
        paint_null = net.painter(x_t, torch.full_like(canvas, net.cfg.null_id), text_t, ~yes, k_t, ins)
    cur_counts = tok.read_inventory(cur)
    imagined = imagine(net, cur, text, k, 4, 1.0, 1.0)
    guided = imagine(net, cur, text, k, 4, 2.0, 1.5, 0.7, cur_counts)
    g = {"cur": cur, "text": text, "text_rows": text_rows, "k": k, "instructed": ins.to(torch.uint8), "cur_counts": cur_counts.astype(np.int64), "shift_logits": shift_logits, "inventory_logits": inv_logits,
         "canvas": canvas, "x_t": x_t, "paint_logits": paint, "paint_null_logits": paint_null,
         "world": imagined["world"], "shift": imagined["shift"], "inventory": imagined["inventory"],
         "guided_world": guided["world"], "guided_shift": guided["shift"], "guided_inventory": guided["inventory"]}
    save_file({k: torch.as_tensor(np.ascontiguousarray(v)).contiguous() for k, v in g.items()},
              str(out_dir / "imaginator.golden.safetensors"))


if __name__ == "__main__":
    main()
