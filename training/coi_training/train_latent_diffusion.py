"""Trains the `latent-diffusion` Imaginator (the paper's design) on the same Goal Drift triplets.

    python -m coi_training.train_latent_diffusion vae  [--steps 1500]
    python -m coi_training.train_latent_diffusion unet [--steps 4000] [--export models/weights]

Needs ``coi_training.tokenize_play`` first (the token caches and ``tiles.safetensors``): frames
are the tokenizer's unlit frames (lighting factored out, as for `coi`). ``vae`` trains the
autoencoder on train-split frames (MSE + L1 + a 1e-6 KL) and fixes the latent scale; ``unet``
freezes it and trains the latent UNet on the train triplets, balanced by event, with the
condition dropout of `coi` (text, image, both: 5% each). Every ``--validate-every`` steps the
strict next-event accuracy is measured on a fixed sample of instructed validation triplets
(DDIM 10 steps, unguided); the best checkpoint (mean of the changed / unchanged accuracies) is
exported. Each stage checkpoints to ``<out>/<stage>.pt`` and resumes from it; ``<stage>-log.csv``
holds the curve.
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
from safetensors.torch import save_file

from .data import PlayData, default_play_root, default_run, display_path
from .imagination_data import Phrasings, latent_quality, load_triplets
from .latent_diffusion import LatentDiffusion, LatentDiffusionConfig, alphas_cumprod, imagine, to_unit
from .runlog import open_log
from .tiles import Tokenizer

REPO = Path(__file__).resolve().parents[2]
DROP = 0.05
KL_WEIGHT = 1e-6
VAL_STEPS = 10  # DDIM steps of the validation imaginations


def unlit(tok: Tokenizer, tokens: np.ndarray) -> np.ndarray:
    return tok.decode(tokens.astype(np.int64))


def save_atomic(obj: dict, path: Path) -> None:
    tmp = path.with_suffix(".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def sched(step: int, steps: int, warmup: int = 200) -> float:
    return min(1.0, step / warmup) * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * min(step, steps) / steps)))


def train_vae(args, data: PlayData, tok: Tokenizer, out: Path) -> None:
    tokens = np.load(data.root / "cache" / "train-tiles.npz")["tokens"]
    val_tokens = np.load(data.root / "cache" / "validation-tiles.npz")["tokens"]
    val = val_tokens[np.random.default_rng(1).choice(len(val_tokens), 512, replace=False)]
    cfg = LatentDiffusionConfig()
    net = LatentDiffusion(cfg)
    opt = torch.optim.AdamW(net.vae.parameters(), lr=args.lr, weight_decay=1e-4)
    ckpt = out / "vae.pt"
    step, wall = 0, 0.0
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        net.vae.load_state_dict(state["vae"])
        opt.load_state_dict(state["opt"])
        step, wall = state["step"], state["wall"]
        print(f"vae: resumed at step {step}", file=sys.stderr)
    print(f"vae: {sum(p.numel() for p in net.vae.parameters()):,} parameters", file=sys.stderr)
    log, writer = open_log(out / "vae-log.csv", ["step", "mse", "kl", "val_mse", "val_tokens_exact", "wall_s"], step)
    while step < args.steps:
        t0 = time.perf_counter()
        rng = np.random.default_rng([args.seed, step])
        x = to_unit(unlit(tok, tokens[rng.integers(len(tokens), size=args.batch)]))
        for g in opt.param_groups:
            g["lr"] = args.lr * sched(step, args.steps)
        mean, logvar = net.vae.encoder(x)
        z = mean + torch.randn_like(mean) * (0.5 * logvar).exp()
        rec = net.vae.decoder(z)
        mse = F.mse_loss(rec, x)
        kl = 0.5 * (mean ** 2 + logvar.exp() - 1 - logvar).sum((1, 2, 3)).mean()
        loss = mse + F.l1_loss(rec, x) + KL_WEIGHT * kl
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        wall += time.perf_counter() - t0
        row = None
        if step % args.validate_every == 0 or step == args.steps:
            row = vae_quality(net, tok, val)
        if step % 20 == 0 or row:
            writer.writerow([step, f"{mse.item():.5f}", f"{kl.item():.1f}", f"{row[0]:.5f}" if row else "",
                             f"{row[1]:.4f}" if row else "", f"{wall:.1f}"])
            log.flush()
            msg = f"vae step {step}/{args.steps} mse {mse.item():.5f} kl {kl.item():.0f} ETA {(args.steps - step) * wall / step / 60:.1f} min"
            if row:
                msg += f" | val mse {row[0]:.5f}, frames whose every tile decodes to its token {row[1]:.3f}"
            print(msg, file=sys.stderr, flush=True)
        if step % args.checkpoint_every == 0 or step == args.steps:
            save_atomic({"vae": net.vae.state_dict(), "opt": opt.state_dict(), "step": step, "wall": wall}, ckpt)
    with torch.no_grad():
        z = torch.cat([net.vae.encoder(to_unit(unlit(tok, tokens[i : i + 256])))[0]
                       for i in np.random.default_rng(2).choice(len(tokens) - 256, 8)])
    scale = float(1.0 / z.std())
    mse, exact = vae_quality(net, tok, val)
    save_atomic({"vae": net.vae.state_dict(), "opt": opt.state_dict(), "step": step, "wall": wall, "latent_scale": scale,
                 "validation": {"mse": mse, "tokens_exact": exact}}, ckpt)
    print(f"vae: latent scale {scale:.4f}; validation mse {mse:.5f}, token-exact frames {exact:.3f}", file=sys.stderr)


@torch.no_grad()
def vae_quality(net: LatentDiffusion, tok: Tokenizer, tokens: np.ndarray) -> tuple[float, float]:
    """Validation MSE in [−1, 1] units, and the share of frames whose reconstruction the
    tokenizer reads back as exactly the original 81 tokens."""
    net.eval()
    frames = unlit(tok, tokens)
    x = to_unit(frames)
    rec = net.vae.decoder(net.vae.encoder(x)[0])
    net.train()
    from .latent_diffusion import to_pixels

    back = tok.encode(to_pixels(rec), [(1.0, False)] * len(frames))
    return float(F.mse_loss(rec.clamp(-1, 1), x)), float((back == tokens).all(1).mean())


def unet_batch(net, tok, trip, phr, rows, rng, ac):
    cfg = net.cfg
    with torch.no_grad():
        cond = net.encode(to_unit(unlit(tok, trip.cur[rows])))
        z0 = net.encode(to_unit(unlit(tok, trip.goal[rows])))
    n = len(rows)
    text = torch.as_tensor(phr.emb[phr.draw(trip.event[rows], rng)])
    u = rng.random(n)
    keep_text = torch.as_tensor(~((u < DROP) | ((u >= 2 * DROP) & (u < 3 * DROP))))
    keep_image = torch.as_tensor(~((u >= DROP) & (u < 3 * DROP)))
    cond = torch.where(keep_image[:, None, None, None], cond, torch.zeros_like(cond))
    t = torch.as_tensor(rng.integers(cfg.timesteps, size=n))
    noise = torch.as_tensor(rng.standard_normal(z0.shape), dtype=torch.float32)
    a = ac[t].float()[:, None, None, None]
    z_t = a.sqrt() * z0 + (1 - a).sqrt() * noise
    k = torch.as_tensor(np.clip(trip.k[rows], 0, cfg.max_horizon))
    ctx = net.unet.context(text, keep_text, k, torch.as_tensor(trip.instructed[rows]))
    return z_t, cond, t, ctx, noise


def evaluate(net, tok, trip, phr, names, steps=VAL_STEPS, text_scale=1.0, image_scale=1.0, batch=256) -> dict:
    net.eval()
    text = phr.emb[phr.draw(trip.event, np.random.default_rng(0))]
    frames = unlit(tok, trip.cur)
    imagined = np.concatenate([imagine(net, frames[i : i + batch], text[i : i + batch], trip.k[i : i + batch], steps,
                                       text_scale, image_scale, noise_for(net.cfg, i, min(batch, len(trip) - i)))
                               for i in range(0, len(trip), batch)])
    net.train()
    return latent_quality(tok, trip, imagined, names)


def noise_for(cfg: LatentDiffusionConfig, first: int, n: int) -> torch.Tensor:
    """The starting noise of rows first … first + n − 1: seeded by row, so batching never changes it."""
    return torch.stack([torch.randn(cfg.latent, 16, 16, generator=torch.Generator().manual_seed(first + i))
                        for i in range(n)])


def score(q: dict) -> float:
    return 0.5 * (q["next_event_changed"] + q["next_event_unchanged"])


def train_unet(args, data: PlayData, tok: Tokenizer, out: Path) -> None:
    vae_state = torch.load(out / "vae.pt", weights_only=False)
    if "latent_scale" not in vae_state:
        sys.exit("train_latent_diffusion: the VAE has not finished (run the `vae` stage first)")
    cfg = LatentDiffusionConfig(unet_widths=(args.width, 2 * args.width), latent_scale=vae_state["latent_scale"])
    net = LatentDiffusion(cfg)
    net.vae.load_state_dict(vae_state["vae"])
    net.vae.requires_grad_(False)
    phr = Phrasings(data, args.weights)
    train = load_triplets(data, "train")
    val_all = load_triplets(data, "validation")
    val = val_all.take(np.random.default_rng(1).permutation(np.flatnonzero(val_all.instructed))[: args.val_size])
    counts = np.bincount(train.event)
    weight = 1.0 / counts[train.event]
    weight /= weight.sum()
    ac = alphas_cumprod(cfg)
    opt = torch.optim.AdamW(net.unet.parameters(), lr=args.lr, weight_decay=1e-4)
    ckpt, best_path = out / "unet.pt", out / "unet-best.pt"
    step, wall, best = 0, 0.0, -1.0
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        if state["config"] != cfg.to_dict():
            sys.exit(f"train_latent_diffusion: {ckpt} was trained with {state['config']}, not {cfg.to_dict()}")
        net.unet.load_state_dict(state["unet"])
        opt.load_state_dict(state["opt"])
        step, wall, best = state["step"], state["wall"], state["best"]
        print(f"unet: resumed at step {step}", file=sys.stderr)
    params = sum(p.numel() for p in net.unet.parameters())
    print(f"unet: {params:,} parameters, {len(train):,} train triplets, {len(val)} validation", file=sys.stderr)
    header = ["step", "loss", "samples_per_s", "val_next_event_changed", "val_next_event_unchanged", "val_shift",
              "val_tiles", "wall_s"]
    log, writer = open_log(out / "unet-log.csv", header, step)
    while step < args.steps:
        t0 = time.perf_counter()
        rng = np.random.default_rng([args.seed, step])
        rows = rng.choice(len(train), size=args.batch, p=weight)
        for g in opt.param_groups:
            g["lr"] = args.lr * sched(step, args.steps)
        z_t, cond, t, ctx, noise = unet_batch(net, tok, train, phr, rows, rng, ac)
        loss = F.mse_loss(net.unet(z_t, cond, t, ctx), noise)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.unet.parameters(), 1.0)
        opt.step()
        step += 1
        dt = time.perf_counter() - t0
        wall += dt
        q = None
        if step % args.validate_every == 0 or step == args.steps:
            q = evaluate(net, tok, val, phr, data.event_names)
            if score(q) > best:
                best = score(q)
                torch.save({"unet": net.unet.state_dict(), "step": step, "validation": q, "config": cfg.to_dict()},
                           best_path)
        if step % 20 == 0 or q:
            writer.writerow([step, f"{loss.item():.4f}", f"{args.batch / dt:.0f}",
                             *((f"{q['next_event_changed']:.4f}", f"{q['next_event_unchanged']:.4f}",
                                f"{q['shift_accuracy']:.4f}", f"{q['tile_accuracy']:.4f}") if q else ("",) * 4),
                             f"{wall:.1f}"])
            log.flush()
            msg = (f"unet step {step}/{args.steps} loss {loss.item():.4f} {args.batch / dt:.0f}/s "
                   f"ETA {(args.steps - step) * wall / step / 60:.1f} min")
            if q:
                msg += (f" | val (instructed) next-event changed {q['next_event_changed']:.3f} unchanged "
                        f"{q['next_event_unchanged']:.3f} shift {q['shift_accuracy']:.3f} tiles {q['tile_accuracy']:.3f}")
            print(msg, file=sys.stderr, flush=True)
        if step % args.checkpoint_every == 0 or step == args.steps:
            save_atomic({"unet": net.unet.state_dict(), "opt": opt.state_dict(), "step": step, "wall": wall,
                         "best": best, "config": cfg.to_dict()}, ckpt)
    state = torch.load(best_path, weights_only=False)
    net.unet.load_state_dict(state["unet"])
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(p.half().float())
    meta = {"command": f"vae --steps {args.vae_steps} && unet --steps {args.steps} --batch {args.batch} --lr {args.lr} "
                       f"--width {args.width} --seed {args.seed}",
            "selected_step": state["step"], "steps": args.steps, "unet_wall_s": round(wall, 1),
            "vae_wall_s": round(vae_state["wall"], 1), "vae_validation": vae_state["validation"],
            "params": {"vae": sum(p.numel() for p in net.vae.parameters()), "unet": params},
            "threads": args.threads, "data": display_path(args.data), "train_triplets": len(train),
            "horizons": [int(train.k.min()), int(train.k.max())],
            "checkpoint_selection": {
                "split": "validation",
                "rule": (f"the best of the checkpoints every {args.validate_every} steps by the mean of the changed / "
                         f"unchanged next-event accuracies on {len(val):,} instructed validation triplets "
                         f"(DDIM {VAL_STEPS} steps, unguided)")},
            "validation": evaluate(net, tok, val, phr, data.event_names)}
    export(net, Path(args.export), meta, val, phr, tok)
    print(f"train_latent_diffusion: exported step {state['step']} to {display_path(args.export)}", file=sys.stderr)


def export(net: LatentDiffusion, out_dir: Path, meta: dict, val, phr: Phrasings, tok: Tokenizer) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().half().contiguous() for k, v in net.state_dict().items()}
    save_file(tensors, str(out_dir / "latent_diffusion.safetensors"))
    (out_dir / "latent_diffusion.json").write_text(json.dumps({"config": net.cfg.to_dict(), **meta}, indent=2) + "\n")
    write_golden(net, out_dir, val, phr, tok)


def write_golden(net: LatentDiffusion, out_dir: Path, val, phr: Phrasings, tok: Tokenizer) -> None:
    """Golden vectors: validation inputs → PyTorch's latents, one UNet output and the imagined
    frames unguided, with text guidance only and with dual guidance (the runtime's three
    batch shapes)."""
    rows = np.arange(3)
    text = phr.emb[phr.draw(val.event[rows], np.random.default_rng(5))]
    frames, k = unlit(tok, val.cur[rows]), val.k[rows]
    net.eval()
    with torch.no_grad():
        x = to_unit(frames)
        latent = net.encode(x)
        decoded = net.decode(latent)
        noise = noise_for(net.cfg, 0, len(rows))
        ins = torch.as_tensor([True, False, True])
        ctx = net.unet.context(torch.as_tensor(text), torch.as_tensor([True, True, False]), torch.as_tensor(k), ins)
        t = torch.as_tensor([999, 500, 20])
        eps = net.unet(noise, latent, t, ctx)
    plain = imagine(net, frames, text, k, 4, 1.0, 1.0, noise)
    text_guided = imagine(net, frames, text, k, 4, 4.0, 1.0, noise)
    guided = imagine(net, frames, text, k, 4, 3.0, 1.5, noise)
    g = {"frames": frames, "text": text, "k": k, "instructed": ins.to(torch.uint8), "keep_text": torch.as_tensor([1, 1, 0], dtype=torch.uint8),
         "latent": latent, "decoded": decoded, "noise": noise, "t": t, "eps": eps,
         "imagined": plain, "text_guided": text_guided, "guided": guided}
    save_file({k: torch.as_tensor(np.ascontiguousarray(v)).contiguous() for k, v in g.items()},
              str(out_dir / "latent_diffusion.golden.safetensors"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", choices=("vae", "unet"))
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--out", default=default_run("latent-diffusion"))
    ap.add_argument("--weights", default=str(REPO / "models/weights"), help="tiles + instruction embeddings")
    ap.add_argument("--export", default=str(REPO / "models/weights"))
    ap.add_argument("--steps", type=int, default=None, help="default: 1500 (vae), 4000 (unet)")
    ap.add_argument("--vae-steps", type=int, default=1500, help="unet: recorded in the card")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=None, help="default: 1e-3 (vae), 3e-4 (unet)")
    ap.add_argument("--width", type=int, default=48, help="UNet channels at 16² (twice that below)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--validate-every", type=int, default=None, help="default: 500 (vae), 1000 (unet)")
    ap.add_argument("--checkpoint-every", type=int, default=100)
    ap.add_argument("--val-size", type=int, default=400)
    args = ap.parse_args()
    vae = args.stage == "vae"
    args.steps = args.steps or (1500 if vae else 4000)
    args.lr = args.lr or (1e-3 if vae else 3e-4)
    args.validate_every = args.validate_every or (500 if vae else 1000)
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = PlayData(args.data)
    tok = Tokenizer.load(Path(args.weights) / "tiles.safetensors")
    train_vae(args, data, tok, out) if vae else train_unet(args, data, tok, out)


if __name__ == "__main__":
    main()
