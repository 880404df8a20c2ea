"""Trains the text-prior baseline (STEVE-1 text): a CVAE from the instruction's MiniLM
embedding to the PolicyNet's goal embedding φ(event frame), ignoring the current frame.
At inference z = 0, so only the decoder is exported.

    python -m coi_training.train_text_prior --weights models/weights

Checkpoints every ``--checkpoint-every`` steps to ``<out>/checkpoint.pt`` and resumes from it
(model, optimizer, step, both random generators); logs ``<out>/log.csv`` (loss, reconstruction,
validation MSE). The pairs are drawn from the seed, so a resumed run sees the same ones.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file
from torch import nn

from .data import PlayData, default_play_root, default_run, display_path
from .goals import InstructionCache, embed_frames, goal_inputs
from .runlog import open_log


@dataclass(frozen=True)
class TextPriorConfig:
    text_dim: int = 384
    goal_dim: int = 512
    latent_dim: int = 64
    hidden: int = 512


class Mlp(nn.Module):
    def __init__(self, dims: list[int]):
        super().__init__()
        self.fc = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims, dims[1:]))

    def forward(self, x):
        for i, fc in enumerate(self.fc):
            x = fc(x)
            if i + 1 < len(self.fc):
                x = F.relu(x)
        return x


class TextPrior(nn.Module):
    """Names mirror `models/src/text_prior.rs` (decoder.fc.{0,1,2})."""

    def __init__(self, cfg: TextPriorConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = Mlp([cfg.text_dim + cfg.goal_dim, cfg.hidden, cfg.hidden, 2 * cfg.latent_dim])
        self.decoder = Mlp([cfg.text_dim + cfg.latent_dim, cfg.hidden, cfg.hidden, cfg.goal_dim])

    def decode(self, text, z=None):
        if z is None:
            z = torch.zeros(text.shape[0], self.cfg.latent_dim)
        return self.decoder(torch.cat([text, z], dim=1))

    def loss(self, text, goal, beta):
        mu, logvar = self.encoder(torch.cat([text, goal], dim=1)).chunk(2, dim=1)
        z = mu + torch.randn_like(mu) * (0.5 * logvar).exp()
        recon = F.mse_loss(self.decode(text, z), goal)
        kl = -0.5 * (1 + logvar - mu.pow(2) - logvar.exp()).sum(1).mean()
        return recon + beta * kl, recon


def event_pairs(data: PlayData, split: str, net, cache: InstructionCache, rng, held_out: tuple[str, ...] = ()):
    """(text row per pair, φ(event frame)) for every instruction event in ``split`` (but those
    of the ``held_out`` events)."""
    targets = {data.event_names.index(t): t for t in data.report["targets"] if t not in held_out}
    ev = data.events
    split_of = np.array([e.split == split for e in data.episode_list])
    keep = np.isin(ev["kind"], list(targets)) & split_of[ev["episode"]]
    frames_cache = data.frames(split)
    have = frames_cache.has(ev["episode"][keep])
    episode, step, kind = ev["episode"][keep][have], ev["step"][keep][have], ev["kind"][keep][have]
    goal = embed_frames(net, frames_cache.frames[frames_cache.rows(episode, step)])
    rows = np.array([rng.choice(cache.train_rows(targets[int(k)])) for k in kind])
    return rows, goal, kind


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--weights", default="models/weights")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--beta", type=float, default=0.01)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=default_run("text_prior"), help="checkpoint and log.csv")
    ap.add_argument("--checkpoint-every", type=int, default=500)
    ap.add_argument("--validate-every", type=int, default=250)
    ap.add_argument("--hold-out-event", action="append", default=[], metavar="EVENT",
                    help="train and validate without this event's pairs (and so its phrasings): a family held out")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    started = time.perf_counter()
    folder = Path(args.weights)
    data, net, cache = goal_inputs(args.data, folder)
    rng = np.random.default_rng(args.seed)
    unknown = set(args.hold_out_event) - set(data.report["targets"])
    if unknown:
        sys.exit(f"train_text_prior: no instruction event {sorted(unknown)} (targets: {data.report['targets']})")
    held = tuple(args.hold_out_event)
    rows, goal, _ = event_pairs(data, "train", net, cache, rng, held)
    vrows, vgoal, _ = event_pairs(data, "validation", net, cache, rng, held)
    text, vtext = cache.embeddings[rows], cache.embeddings[vrows]
    prep = time.perf_counter() - started
    model = TextPrior(TextPriorConfig(goal_dim=net.cfg.goal_dim))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt, start, train_s = out / "checkpoint.pt", 0, 0.0
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        start, train_s = state["step"], state["train_s"]
        print(f"train_text_prior: resumed at step {start}", file=sys.stderr)
    log, writer = open_log(out / "log.csv", ["step", "loss", "recon", "validation_mse", "train_s"], start)
    for step in range(start + 1, args.steps + 1):
        t0 = time.perf_counter()
        idx = torch.from_numpy(rng.integers(0, len(rows), args.batch))
        loss, recon = model.loss(text[idx], goal[idx], args.beta)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        train_s += time.perf_counter() - t0
        val = ""
        if step % args.validate_every == 0 or step == args.steps:
            with torch.no_grad():
                val = f"{F.mse_loss(model.decode(vtext), vgoal).item():.5f}"
            print(f"train_text_prior: step {step}/{args.steps} loss {loss.item():.4f} recon {recon.item():.4f} "
                  f"validation MSE {val}", file=sys.stderr)
        if step % 10 == 0 or val:
            writer.writerow([step, f"{loss.item():.5f}", f"{recon.item():.5f}", val, f"{train_s:.1f}"])
            log.flush()
        if step % args.checkpoint_every == 0:
            tmp = ckpt.with_suffix(".tmp")
            torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "train_s": train_s,
                        "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}, tmp)
            os.replace(tmp, ckpt)
    log.close()
    model.eval()
    with torch.no_grad():
        val_mse = F.mse_loss(model.decode(vtext), vgoal).item()
        base_mse = F.mse_loss(goal.mean(0, keepdim=True).expand_as(vgoal), vgoal).item()
        cos = F.cosine_similarity(model.decode(vtext), vgoal).mean().item()
    wall = time.perf_counter() - started
    decoder = {f"decoder.{k}": v.detach().half().contiguous() for k, v in model.decoder.state_dict().items()}
    save_file(decoder, str(folder / "text_prior.safetensors"))
    meta = {"config": asdict(model.cfg), "steps": args.steps, "beta": args.beta, "pairs_train": int(len(rows)),
            "pairs_validation": int(len(vrows)), "validation_mse": val_mse, "validation_mse_of_mean_goal": base_mse,
            "validation_cosine": cos, "wall_s": round(wall, 1), "prepare_s": round(prep, 1),
            "train_s": round(train_s, 1), "held_out_events": args.hold_out_event}
    (folder / "text_prior.json").write_text(json.dumps(meta, indent=2) + "\n")
    with torch.no_grad():
        for p in model.decoder.parameters():
            p.copy_(p.half().float())
        t = cache.embeddings[:4].contiguous()
        save_file({"text": t, "goal_embedding": model.decode(t).contiguous()},
                  str(folder / "text_prior.golden.safetensors"))
    (folder / "text_prior.md").write_text(f"""# Text prior (`text_prior.safetensors`)

STEVE-1(text) baseline: a CVAE from the instruction's all-MiniLM-L6-v2 embedding to the
PolicyNet's goal embedding φ(event frame); the current frame is ignored, z = 0 at inference
(only the decoder is stored, float16 values). Architecture: `training/coi_training/train_text_prior.py`
= `models/src/text_prior.rs`.

- **Data**: every instruction event (t*) of the train split of `{display_path(args.data)}`, {len(rows):,} pairs, each
  with a random train phrasing; φ from `policy_net.safetensors`.
- **Command**: `coi train text-prior` ({args.steps} steps of {args.batch}, β = {args.beta}); {train_s:.0f} s of
  training steps on this machine ({wall:.0f} s for the last invocation, loading included).
- **Validation** ({len(vrows):,} pairs): MSE {val_mse:.4f} (predicting the mean goal: {base_mse:.4f}),
  mean cosine {cos:.3f}.
""")
    print(f"train_text_prior: done in {wall:.0f} s: validation MSE {val_mse:.4f} (mean-goal {base_mse:.4f}), cosine {cos:.3f}")


if __name__ == "__main__":
    main()
