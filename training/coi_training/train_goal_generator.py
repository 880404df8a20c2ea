"""Trains the Goal Generator (`goal_generator.py`) on the `coi` Imaginator's own imaginations.

    python -m coi_training.train_goal_generator prepare           # imagine train / validation / test triplets
    python -m coi_training.train_goal_generator train --design mse
    python -m coi_training.train_goal_generator train --design policy

``prepare`` imagines Goal Drift triplets with the committed Imaginator exactly as imaginator-proc
does (the card's decoding, as instructed, a random train phrasing, lit as the observation), and
stores φ of the imagination, of the observation and of the true sub-goal (the PolicyNet's goal
encoder) in ``$COI_CACHE/train/goal-generator/pairs-<split>.npz``: train triplets balanced by
event; validation and test triplets where the expert followed the instruction (the runtime's
case). ``train`` fits the CVAE to φ(true sub-goal) (design ``mse``: reconstruction + β·KL), and
with ``--design policy`` also to what the PolicyNet *does* with it: the KL from π(· | frame,
φ(true sub-goal)) to π(· | frame, generated goal) on the expert's frames between the observation
and the sub-goal (the policy is frozen; the goal is fixed for those frames at runtime too).
Checkpoints every ``--checkpoint-every`` steps to ``<run>/checkpoint.pt`` and resumes from it;
keeps the step with the lowest validation policy KL as ``<run>/best.pt``; logs ``<run>/log.csv``.
Which design goes into the runtime is chosen by ``goal_generator_report select``.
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

from .data import PlayData, cache_root, default_play_root
from .goal_generator import GoalGenerator, GoalGeneratorConfig
from .goals import embed_frames, load_policy_net
from .imagination_data import Phrasings, load_triplets
from .imagination_report import REPO, load_net, run
from .runlog import open_log
from .tiles import WORLD_TILES, Tokenizer, to_tiles

SIZES = {"train": 24000, "validation": 1500, "test": 2000}
CHUNK = 1024


def run_root() -> Path:
    return cache_root() / "train" / "goal-generator"


def balanced(event: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` rows, the same number per event (drawn with replacement where an event has fewer)."""
    kinds = np.unique(event)
    per = n // len(kinds)
    rows = [rng.choice(np.flatnonzero(event == e), size=per, replace=(event == e).sum() < per) for e in kinds]
    return rng.permutation(np.concatenate(rows))


def lit_like(tok: Tokenizer, tokens: np.ndarray, observations: np.ndarray) -> np.ndarray:
    """Decodes ``tokens`` lit as each observation (the lighting imaginator-proc estimates)."""
    modes = [tok.estimate_mode(t) for t in to_tiles(observations)]
    out = np.empty_like(observations)
    for mode in set(modes):
        rows = np.array([i for i, m in enumerate(modes) if m == mode])
        out[rows] = tok.decode(tokens[rows], mode)
    return out


@torch.no_grad()
def prepare(args) -> None:
    data = PlayData(args.data)
    weights = Path(args.weights)
    tok = Tokenizer.load(weights / "tiles.safetensors")
    imaginator, card = load_net(weights)
    how = card["decoding"]
    policy = load_policy_net(weights / "policy_net.safetensors")
    phr = Phrasings(data, weights)
    out_dir = run_root()
    out_dir.mkdir(parents=True, exist_ok=True)
    for split in args.splits.split(","):
        path = out_dir / f"pairs-{split}.npz"
        if path.exists():
            print(f"prepare: {path.name} exists, kept", file=sys.stderr)
            continue
        rng = np.random.default_rng({"train": 0, "validation": 1, "test": 2}[split])
        trip = load_triplets(data, split)
        if split == "train":
            rows = balanced(trip.event, SIZES[split], rng)
        else:
            ins = np.flatnonzero(trip.instructed)
            rows = rng.choice(ins, size=min(SIZES[split], len(ins)), replace=False)
        trip = trip.take(rows)
        text_rows = phr.draw(trip.event, rng)
        cache = data.frames(split)
        cols = {name: [] for name in ("imagined", "frame", "goal")}
        started = time.perf_counter()
        for i in range(0, len(trip), CHUNK):
            sub = trip.take(np.arange(i, min(i + CHUNK, len(trip))))
            r = run(imaginator, tok, sub, phr.emb[text_rows[i : i + CHUNK]], how)
            tokens = tok.draw_inventory(np.concatenate([r["world"], sub.cur[:, WORLD_TILES:]], 1), r["inventory"])
            obs = np.asarray(cache.frames[cache.rows(sub.episode, sub.obs_step)])
            goal = np.asarray(cache.frames[cache.rows(sub.episode, sub.obs_step + sub.k)])
            for name, frames in (("imagined", lit_like(tok, tokens, obs)), ("frame", obs), ("goal", goal)):
                cols[name].append(embed_frames(policy, frames).half().numpy())
            done = min(i + CHUNK, len(trip))
            print(f"\rprepare {split}: {done:,}/{len(trip):,} triplets imagined "
                  f"({time.perf_counter() - started:.0f} s)", end="", file=sys.stderr)
        print(file=sys.stderr)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **{f"phi_{k}": np.concatenate(v) for k, v in cols.items()}, text_row=text_rows,
                 episode=trip.episode, obs_step=trip.obs_step, k=trip.k, event=trip.event,
                 instructed=trip.instructed, decoding=json.dumps(how))
        os.replace(tmp, path)


class Pairs:
    """One split's prepared pairs as tensors."""

    def __init__(self, split: str, phr: Phrasings):
        z = np.load(run_root() / f"pairs-{split}.npz")
        self.imagined, self.frame, self.goal = (torch.from_numpy(z[f"phi_{k}"].astype(np.float32))
                                                for k in ("imagined", "frame", "goal"))
        self.text = torch.from_numpy(phr.emb[z["text_row"]])
        self.text_row, self.event = z["text_row"], z["event"]
        self.episode, self.obs_step, self.k = z["episode"], z["obs_step"], z["k"]

    def __len__(self) -> int:
        return len(self.k)


def policy_kl(policy, features: torch.Tensor, target: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """KL(π(· | s, target) ‖ π(· | s, goal)), averaged over the rows."""
    with torch.no_grad():
        teacher = F.log_softmax(policy.act(features, target), -1)
    student = F.log_softmax(policy.act(features, goal), -1)
    return (teacher.exp() * (teacher - student)).sum(-1).mean()


@torch.no_grad()
def validate(model, policy, val: Pairs, frames: np.ndarray) -> dict:
    """Validation at z = 0: φ-space MSE, the policy KL and agreement of the likeliest action
    with the one under φ(true sub-goal), on the observations; the identity path beside it."""
    feats = policy.encode_frame(torch.from_numpy(frames))
    best = policy.act(feats, val.goal).argmax(-1)
    out = {}
    for name, g in (("generated", model.decode(val.imagined, val.frame, val.text)), ("identity", val.imagined)):
        out[name] = {"mse": F.mse_loss(g, val.goal).item(), "policy_kl": policy_kl(policy, feats, val.goal, g).item(),
                     "agreement": (policy.act(feats, g).argmax(-1) == best).float().mean().item()}
    return out


def train(args) -> None:
    torch.manual_seed(args.seed)
    data = PlayData(args.data)
    weights = Path(args.weights)
    phr = Phrasings(data, weights)
    policy = load_policy_net(weights / "policy_net.safetensors").requires_grad_(False)
    tr, val = Pairs("train", phr), Pairs("validation", phr)
    cache = data.frames("train")
    vcache = data.frames("validation")
    vframes = np.asarray(vcache.frames[vcache.rows(val.episode, val.obs_step)])
    cfg = GoalGeneratorConfig(goal_channels=policy.cfg.goal_channels, grid=policy.cfg.grid)
    model = GoalGenerator(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr)
    out = run_root() / args.design
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    ckpt, start, train_s, best = out / "checkpoint.pt", 0, 0.0, None
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        start, train_s, best = state["step"], state["train_s"], state["best"]
        print(f"train_goal_generator: resumed {args.design} at step {start}", file=sys.stderr)
    log, writer = open_log(out / "log.csv", ["step", "loss", "recon", "kl", "policy_kl", "val_mse", "val_policy_kl",
                                             "val_agreement", "train_s"], start)
    for step in range(start + 1, args.steps + 1):
        t0 = time.perf_counter()
        model.train()
        idx = rng.integers(0, len(tr), args.batch)
        it = torch.from_numpy(idx)
        imagined, frame, text, goal = tr.imagined[it], tr.frame[it], tr.text[it], tr.goal[it]
        mu, logvar = model.posterior(imagined, frame, text, goal)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        pred = model.decode(imagined, frame, text, z)
        recon = F.mse_loss(pred, goal)
        kl = -0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(1).mean()
        loss = recon + args.beta * kl
        pkl = torch.zeros(())
        if args.design == "policy":
            # A frame on the expert's way from the observation to the sub-goal (both ends included).
            j = rng.integers(0, tr.k[idx] + 1)
            f = np.asarray(cache.frames[cache.rows(tr.episode[idx], tr.obs_step[idx] + j)])
            with torch.no_grad():
                feats = policy.encode_frame(torch.from_numpy(f))
            pkl = policy_kl(policy, feats, goal, pred)
            loss = loss + args.policy_weight * pkl
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        train_s += time.perf_counter() - t0
        v = None
        if step % args.validate_every == 0 or step == args.steps:
            model.eval()
            v = validate(model, policy, val, vframes)
            g, ident = v["generated"], v["identity"]
            if best is None or g["policy_kl"] < best["policy_kl"]:
                best = {"step": step, **g}
                torch.save({"model": model.state_dict(), "config": cfg.to_dict(), "step": step, "validation": v}, out / "best.pt")
            print(f"train_goal_generator {args.design}: step {step}/{args.steps} loss {loss.item():.4f} | validation "
                  f"MSE {g['mse']:.4f} (identity {ident['mse']:.4f}) policy KL {g['policy_kl']:.4f} "
                  f"({ident['policy_kl']:.4f}) agreement {g['agreement']:.3f} ({ident['agreement']:.3f})",
                  file=sys.stderr)
        if step % 10 == 0 or v:
            writer.writerow([step, f"{loss.item():.5f}", f"{recon.item():.5f}", f"{kl.item():.4f}", f"{pkl.item():.5f}",
                             *([f"{v['generated'][m]:.5f}" for m in ("mse", "policy_kl", "agreement")] if v else ["", "", ""]),
                             f"{train_s:.1f}"])
            log.flush()
        if step % args.checkpoint_every == 0 or step == args.steps:
            tmp = ckpt.with_suffix(".tmp")
            torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "train_s": train_s,
                        "best": best, "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, tmp)
            os.replace(tmp, ckpt)
    log.close()
    meta = {"design": args.design, "config": cfg.to_dict(), "steps": args.steps, "batch": args.batch, "lr": args.lr,
            "beta": args.beta, "policy_weight": args.policy_weight if args.design == "policy" else 0.0,
            "seed": args.seed, "train_pairs": len(tr), "validation_pairs": len(val), "train_s": round(train_s, 1),
            "threads": torch.get_num_threads(), "best": best,
            "command": f"python -m coi_training.train_goal_generator train --design {args.design} --steps {args.steps} "
                       f"--batch {args.batch} --lr {args.lr} --beta {args.beta} --policy-weight {args.policy_weight} "
                       f"--seed {args.seed}"}
    (out / "run.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"train_goal_generator {args.design}: done, {train_s:.0f} s of steps; best step {best['step']}", file=sys.stderr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=("prepare", "train"))
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--weights", default=str(REPO / "models/weights"))
    ap.add_argument("--splits", default="train,validation,test", help="prepare: which splits")
    ap.add_argument("--design", choices=("mse", "policy"), default="policy")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--beta", type=float, default=0.01)
    ap.add_argument("--policy-weight", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--checkpoint-every", type=int, default=250)
    ap.add_argument("--validate-every", type=int, default=250)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    prepare(args) if args.mode == "prepare" else train(args)


if __name__ == "__main__":
    main()
