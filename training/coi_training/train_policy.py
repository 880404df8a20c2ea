"""Trains the PolicyNet by behaviour cloning on hindsight-relabelled expert play.

    python -m coi_training.train_policy --out runs/train/policy_net

DAgger rounds fine-tune a committed network (``--init``) on the play data plus the labelled
rollouts of ``coi dagger`` (``--dagger`` round folders, ``--dagger-share`` of every batch).

Checkpoints every ``--checkpoint-every`` steps to ``<out>/checkpoint.pt`` and resumes from it;
logs ``<out>/log.csv`` (loss, accuracy, validation, samples/s); at the end exports
``<export>/policy_net.safetensors`` (names = the Rust module's), ``policy_net.json`` (config)
and ``policy_net.golden.safetensors`` (fixed inputs → outputs for the Rust parity test).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file

from .dagger import DaggerData
from .data import PlayData, default_play_root, default_run, display_path
from .policy_net import PolicyNet, PolicyNetConfig, guided_logits
from .runlog import open_log
from .tiles import GRID, TILE, WORLD_ROWS

VITAL_SLOTS = 4  # health, food, drink, energy: the first four inventory slots (Crafter draws them first)


def to_tensors(obs, goal, action, has_goal, expert):
    return (torch.from_numpy(np.ascontiguousarray(obs)), torch.from_numpy(np.ascontiguousarray(goal)),
            torch.from_numpy(action.astype(np.int64)), torch.from_numpy(has_goal), torch.from_numpy(expert))


def batch_tensors(data: PlayData, split: str, pairs, rows, history: int):
    return to_tensors(*data.hindsight_batch(split, pairs, rows, history))


def mixed_batch(data, pairs, rows, dagger, dagger_rows, rng, history: int, with_next: bool = False):
    """Play-data hindsight rows, then DAgger rows, in one batch; how many rows are play's;
    which actions step onto lava at each row (bool [B, actions], privileged: for the loss only);
    and, ``with_next``, the play rows' frames one step later (else None)."""
    play = data.hindsight_batch("train", pairs, rows, history)
    lava = data.lava_batch("train", pairs, rows)
    after = torch.from_numpy(data.next_frames("train", pairs, rows)) if with_next else None
    if dagger is None or len(dagger_rows) == 0:
        return to_tensors(*play), len(play[0]), torch.from_numpy(lava), after
    # DAgger states keep their oracle goal: their labels follow five tasks' instructions, which
    # a policy without a goal cannot tell apart, so the unconditional policy learns from play.
    labelled = dagger.batch(dagger_rows, rng, drop_goal=0.0, history=history)
    lava = np.concatenate([lava, dagger.lava_moves[dagger_rows]])
    return (to_tensors(*(np.concatenate([a, b]) for a, b in zip(play, labelled))), len(play[0]),
            torch.from_numpy(lava), after)


def student_logits(net: PolicyNet, obs, goal, has_goal):
    return net(obs, net.embed_goal(goal) * has_goal[:, None].float())


def label_loss(logits, action, expert):
    """Cross-entropy on the expert's labels (rows where ``expert``) and the accuracy there."""
    mask = expert.float()
    ce = F.cross_entropy(logits, action.clamp(min=0), reduction="none")
    loss = (ce * mask).sum() / mask.sum().clamp(min=1.0)
    correct = ((logits.argmax(1) == action).float() * mask).sum() / mask.sum().clamp(min=1.0)
    return loss, correct


def loss_on(net: PolicyNet, obs, goal, action, has_goal, expert):
    return label_loss(student_logits(net, obs, goal, has_goal), action, expert)


def distill_loss(logits, teacher: PolicyNet, scale: float, obs, goal, has_goal):
    """Guidance distillation: the student's plain conditional policy learns the teacher's
    guided one (scale ``scale``) where a goal is given and the teacher's unconditional one
    where none is, so it acts in one pass what the teacher needs two for."""
    with torch.no_grad():
        emb = teacher.embed_goal(goal) * has_goal[:, None].float()
        seen = obs[..., : teacher.cfg.frame_channels]  # a teacher without history sees the current frame
        target = torch.where(has_goal[:, None], guided_logits(teacher, seen, emb, scale), teacher(seen, emb))
    loss = F.kl_div(F.log_softmax(logits, 1), F.log_softmax(target, 1), log_target=True, reduction="batchmean")
    correct = (logits.argmax(1) == target.argmax(1)).float().mean()
    return loss, correct


def lava_mass(logits, lava):
    """Per row: the probability the policy gives to the actions that step onto lava."""
    return (F.softmax(logits, 1) * lava.float()).sum(1)


def lava_loss(logits, lava):
    """−log(1 − p(step onto lava)), averaged over the rows where some action would: the one
    mistake play never labels (the expert avoids lava, perturbed steps are no labels) and the
    one that ends an episode."""
    near = lava.any(1)
    if not near.any():
        return logits.new_zeros(())
    return -torch.log1p(-lava_mass(logits[near], lava[near]).clamp(max=1 - 1e-6)).mean()


def inventory_changes(obs, goal):
    """Per row: the goal frame's non-vital inventory slots (items and tools, drawn unlit below the
    world view) differ from the current frame's, i.e. reaching the goal takes collecting,
    placing or crafting something."""
    top = WORLD_ROWS * TILE
    region = lambda f: torch.cat([f[:, top : top + TILE, VITAL_SLOTS * TILE : GRID * TILE, :3].flatten(1),
                                  f[:, top + TILE : top + 2 * TILE, : GRID * TILE, :3].flatten(1)], 1)
    return (region(obs) != region(goal)).any(1)


def decisive_steps(obs, after, goal):
    """Per row: the row's action made the inventory change its goal shows — the non-vital
    inventory one step later differs from now and equals the goal's. Such an action is a
    hindsight label for that goal even where it was a perturbation (planting a sapling, say,
    which the expert never does)."""
    return inventory_changes(obs, after) & ~inventory_changes(after, goal)


def batch_loss(net: PolicyNet, teacher: PolicyNet | None, scale: float, dagger_labels: bool, batch, n_play: int,
               lava, lava_weight: float, inventory_weight: float = 0.0, after=None, decisive_weight: float = 0.0):
    """The loss of one batch: cross-entropy on the labels; with a teacher, distillation — on
    every row, or, with ``dagger_labels``, on the play rows while the DAgger rows learn the
    expert's labels (weighted by their share of the batch); plus ``lava_weight`` × the lava
    loss over every row; plus ``inventory_weight`` × the cross-entropy on the labels of the
    rows whose goal needs an inventory change (the goals a policy that walks well still misses);
    plus ``decisive_weight`` × the cross-entropy on the recorded actions, perturbed ones
    included, of the play rows whose action made the goal's inventory change (``after``: the
    play rows' next frames)."""
    obs, goal, action, has_goal, expert = batch
    logits = student_logits(net, obs, goal, has_goal)
    if teacher is None:
        loss, acc = label_loss(logits, action, expert)
    elif not dagger_labels or n_play == len(obs):
        loss, acc = distill_loss(logits, teacher, scale, obs, goal, has_goal)
    else:
        share = (len(obs) - n_play) / len(obs)
        l_play, a_play = distill_loss(logits[:n_play], teacher, scale, obs[:n_play], goal[:n_play], has_goal[:n_play])
        l_dagger, a_dagger = label_loss(logits[n_play:], action[n_play:], expert[n_play:])
        loss, acc = (1 - share) * l_play + share * l_dagger, (1 - share) * a_play + share * a_dagger
    if lava_weight:
        loss = loss + lava_weight * lava_loss(logits, lava)
    if inventory_weight:
        rows = has_goal & inventory_changes(obs, goal)
        if rows.any():
            loss = loss + inventory_weight * label_loss(logits[rows], action[rows], expert[rows])[0]
    if decisive_weight:
        play = slice(0, n_play)
        rows = has_goal[play] & (action[play] >= 0) & decisive_steps(obs[play, ..., :3], after, goal[play])
        if rows.any():
            loss = loss + decisive_weight * F.cross_entropy(logits[play][rows], action[play][rows])
    return loss, acc


@torch.no_grad()
def validate(net: PolicyNet, data: PlayData, batches: list, lava_batch: tuple | None = None) -> dict:
    net.eval()
    out = {}
    if lava_batch is not None:  # validation states where some move steps onto lava, with their goals
        obs, goal, _, has_goal, _, lava = lava_batch
        out["val_lava_mass"] = float(lava_mass(student_logits(net, obs, goal, has_goal), lava).mean())
    for name, drop in (("goal", False), ("nogoal", True)):
        losses, accs = [], []
        for obs, goal, action, has_goal, expert in batches:
            hg = torch.zeros_like(has_goal) if drop else has_goal
            loss, acc = loss_on(net, obs, goal, action, hg, expert)
            losses.append(loss.item())
            accs.append(acc.item())
        out[f"val_loss_{name}"] = float(np.mean(losses))
        out[f"val_acc_{name}"] = float(np.mean(accs))
    net.train()
    return out


def with_history(state: dict, history: int) -> dict:
    """Weights of a network with fewer stacked frames, grown to ``history``: the new frames'
    input weights start at zero, so the grown network acts exactly as the one it came from."""
    w = state["frame_encoder.patch.weight"]
    grow = 3 * (1 + history) - w.shape[1]
    if grow < 0:
        raise ValueError(f"--init sees {w.shape[1] // 3 - 1} earlier frames, more than --history {history}")
    if grow:
        state = {**state, "frame_encoder.patch.weight": torch.cat([w, w.new_zeros(w.shape[0], grow, *w.shape[2:])], 1)}
    return state


def round_to_half(net: PolicyNet) -> None:
    """Rounds the weights to float16 values (half the file size); everything after — the
    validation figures in the card and the golden vectors — uses the rounded network."""
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(p.half().float())


def real_pairs(batches: list, count: int = 8):
    """The first ``count`` validation pairs with a goal that moved the player's view, and the
    expert's action: real frames for the golden file, on which the goal must move the policy
    toward the expert's action (Rust tests)."""
    obs, goal, act = [], [], []
    for b_obs, b_goal, b_action, has_goal, expert in batches:
        for i in range(len(b_obs)):
            if has_goal[i] and expert[i] and not torch.equal(b_obs[i, :49, :, :3], b_goal[i, :49]):
                obs.append(b_obs[i])
                goal.append(b_goal[i])
                act.append(b_action[i])
            if len(obs) == count:
                return torch.stack(obs), torch.stack(goal), torch.stack(act)
    raise RuntimeError("too few validation pairs with a goal")


def export(net: PolicyNet, out_dir: Path, meta: dict, real: tuple) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().half().contiguous() for k, v in net.state_dict().items()}
    save_file(tensors, str(out_dir / "policy_net.safetensors"))
    config = {**net.cfg.to_dict(), "goal_dim": net.cfg.goal_dim}
    (out_dir / "policy_net.json").write_text(json.dumps({"config": config, **meta}, indent=2) + "\n")
    # Golden vectors: seeded frames → φ embeddings and logits, checked by the Rust parity test.
    g = torch.Generator().manual_seed(1234)
    goal = torch.randint(0, 256, (4, 64, 64, 3), generator=g, dtype=torch.uint8)
    obs = torch.randint(0, 256, (4, 64, 64, net.cfg.frame_channels), generator=g, dtype=torch.uint8)
    net.eval()
    with torch.no_grad():
        emb = net.embed_goal(goal)
        logits = net(obs, emb)
        logits_uncond = net(obs, torch.zeros_like(emb))
        real_obs, real_goal, real_action = real
        real_logits = net(real_obs, net.embed_goal(real_goal))
        real_uncond = net(real_obs, torch.zeros_like(net.embed_goal(real_goal)))
    save_file({"obs": obs, "goal_frame": goal, "goal_embedding": emb.contiguous(), "logits": logits.contiguous(),
               "logits_uncond": logits_uncond.contiguous(), "real_obs": real_obs.contiguous(),
               "real_goal_frame": real_goal.contiguous(), "real_logits": real_logits.contiguous(),
               "real_logits_uncond": real_uncond.contiguous(),
               "real_action": real_action.contiguous()}, str(out_dir / "policy_net.golden.safetensors"))
    params = sum(p.numel() for p in net.parameters())
    v = meta["validation"]
    cfg = net.cfg
    card = f"""# PolicyNet (`policy_net.safetensors`)

π(action | frame, goal map) with its goal encoder φ(goal frame) → a {cfg.goal_channels}×{cfg.grid}×{cfg.grid} map
({cfg.goal_dim} floats in the `Goal` payload), fused with the frame's map before the spatial layers end
(`{cfg.fusion}` design). Architecture: `training/coi_training/policy_net.py` = `models/src/policy_net.rs`
({params:,} parameters, stored as float16 values; config in `policy_net.json`).

- **Data**: `{meta['data']}` ({meta['frames_train']:,} train frames of scripted-expert play, `coi collect`);
  hindsight goals packed STEVE-1 style, gaps {meta['hindsight']['gap_min']}–{meta['hindsight']['gap_max']} steps,
  goal dropped for {meta['hindsight']['drop_goal']:.0%} of samples (unconditional policy / guidance);
  loss only on the expert's own actions (perturbed steps are inputs, never labels).
{provenance_lines(meta)}- **Command**: `coi train policy-net -- {meta['command']}`
- **Training**: {meta['steps']} steps of {meta['batch']}, AdamW lr {meta['lr']}, {meta['threads']} threads,
  {meta['train_wall_s'] / 60:.1f} min of step time on this machine (2 cores).
- **Validation** (8 × 256 hindsight pairs of the validation split, goal never dropped):
  cross-entropy {v['val_loss_goal']:.3f} / accuracy {v['val_acc_goal']:.3f} with the goal;
  {v['val_loss_nogoal']:.3f} / {v['val_acc_nogoal']:.3f} without it (zero map).
- **Parity**: `policy_net.golden.safetensors` holds seeded inputs and PyTorch's outputs;
  `cargo test -p coi-models --test parity` checks candle against them (max abs error ≤ 1e-4).
"""
    (out_dir / "policy_net.md").write_text(card)


def provenance_lines(meta: dict) -> str:
    """Card lines for a network that did not start from scratch."""
    lines = ""
    if "distilled_guidance" in meta:
        lines += (f"- **Guidance distilled**: the plain policy (guidance 1, one pass) learned the guided policy at scale "
                  f"{meta['distilled_guidance']} of `{meta.get('teacher', meta['init'])}` (KL to its logits; labels unused).\n")
    if "lava_loss" in meta:
        lines += (f"- **Lava loss**: {meta['lava_loss']} × −log(1 − p(a move onto lava)) on every state beside lava "
                  f"(from the recorded semantic map, which the policy never sees).\n")
    d = meta.get("dagger")
    if not d:
        return lines
    use = ("as inputs only (the targets are the teacher's logits)" if "distilled_guidance" in meta and not d.get("labels")
           else "labelled with the scripted expert's action, paired with the oracle goal the policy acted on")
    return lines + (f"- **DAgger states**: started from `{d['init']}`; {d['share']:.0%} of every batch from {d['samples']:,} "
                    f"states of {d['episodes']} `coi dagger` rollouts ({', '.join(f'`{r}`' for r in d['rounds'])}), "
                    f"φ {d.get('goal_encoder', 'trained')}, {use}.\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=default_play_root())
    ap.add_argument("--out", default=default_run("policy_net"))
    ap.add_argument("--export", default="models/weights")
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=5e-4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--drop-goal", type=float, default=0.1)
    ap.add_argument("--gap-min", type=int, default=2)
    ap.add_argument("--gap-max", type=int, default=20)
    ap.add_argument("--fusion", default=PolicyNetConfig.fusion, choices=("tile", "stride16"))
    ap.add_argument("--width", type=int, default=PolicyNetConfig.width)
    ap.add_argument("--goal-channels", type=int, default=PolicyNetConfig.goal_channels)
    ap.add_argument("--trunk", type=int, default=PolicyNetConfig.trunk)
    ap.add_argument("--hidden", type=int, default=PolicyNetConfig.hidden)
    ap.add_argument("--history", type=int, default=PolicyNetConfig.history, choices=(0, 1),
                    help="earlier frames the policy also sees (0 or 1)")
    ap.add_argument("--init", help="start from these weights (a policy_net.safetensors), not from scratch")
    ap.add_argument("--dagger", nargs="*", default=[], help="`coi dagger` round folders to aggregate")
    ap.add_argument("--freeze-goal-encoder", action="store_true",
                    help="keep φ as initialised, so every goal producer trained on it stays valid")
    ap.add_argument("--distill-guidance", type=float, metavar="SCALE",
                    help="distil the --init network's guided policy at SCALE into the plain one (labels unused)")
    ap.add_argument("--dagger-labels", action="store_true",
                    help="with --distill-guidance: the DAgger states learn the expert's labels, not the teacher's logits")
    ap.add_argument("--dagger-share", type=float, default=0.5, help="share of every batch from the DAgger states")
    ap.add_argument("--dagger-lava-weight", type=float, default=1.0,
                    help="DAgger states within 2 tiles of lava are drawn this many times as often")
    ap.add_argument("--teacher", help="with --distill-guidance: the teacher's weights (default: --init)")
    ap.add_argument("--lava-loss", type=float, default=0.0, metavar="WEIGHT",
                    help="add WEIGHT × −log(1 − p(step onto lava)) over the states where a move would "
                         "(from the recorded semantic map; the policy never sees it)")
    ap.add_argument("--inventory-weight", type=float, default=0.0, metavar="WEIGHT",
                    help="add WEIGHT × the label cross-entropy of the rows whose goal frame shows another non-vital "
                         "inventory than the current frame")
    ap.add_argument("--decisive-weight", type=float, default=0.0, metavar="WEIGHT",
                    help="add WEIGHT × the cross-entropy on the recorded action (perturbed ones too) of the play rows "
                         "whose action made the non-vital inventory change that their goal frame shows")
    ap.add_argument("--checkpoint-every", type=int, default=250)
    ap.add_argument("--validate-every", type=int, default=500)
    ap.add_argument("--export-only", action="store_true", help="export the checkpoint in --out, train nothing")
    args = ap.parse_args()

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    data = PlayData(args.data)
    cfg = PolicyNetConfig(fusion=args.fusion, width=args.width, goal_channels=args.goal_channels, trunk=args.trunk,
                          hidden=args.hidden, history=args.history)
    if cfg.goal_dim > 1024:
        ap.error(f"a goal map of {cfg.goal_dim} floats does not fit the Goal payload (1024)")
    net = PolicyNet(cfg)
    if args.init:
        init = {k: v.float() for k, v in load_file(args.init).items()}
        net.load_state_dict(with_history(init, cfg.history))
    dagger = DaggerData(args.dagger) if args.dagger else None
    n_dagger = int(round(args.batch * args.dagger_share)) if dagger is not None else 0
    if dagger is not None:
        print(f"train_policy: {len(dagger):,} DAgger states from {dagger.episodes} episodes "
              f"({int(dagger.near_lava.sum()):,} near lava), {n_dagger} per batch", file=sys.stderr)
    dagger_p = dagger.sampling_weights(args.dagger_lava_weight) if dagger is not None else None
    teacher = None
    if args.distill_guidance is not None:
        if not args.init:
            ap.error("--distill-guidance needs --init (the teacher)")
        teacher_state = {k: v.float() for k, v in load_file(args.teacher).items()} if args.teacher else init
        teacher = PolicyNet(replace(cfg, history=teacher_state["frame_encoder.patch.weight"].shape[1] // 3 - 1))
        teacher.load_state_dict(teacher_state)
        teacher.eval().requires_grad_(False)
    if args.freeze_goal_encoder:
        net.goal_encoder.requires_grad_(False)
    opt = torch.optim.AdamW([p for p in net.parameters() if p.requires_grad], lr=args.lr, weight_decay=1e-4)
    step, epoch, pos, wall = 0, 0, 0, 0.0
    ckpt = out / "checkpoint.pt"
    if ckpt.exists():
        state = torch.load(ckpt, weights_only=False)
        if state.get("config", cfg.to_dict()) != cfg.to_dict():
            sys.exit(f"train_policy: {ckpt} was trained with {state['config']}, not {cfg.to_dict()}")
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["opt"])
        step, epoch, pos, wall = state["step"], state["epoch"], state["pos"], state["wall"]
        print(f"train_policy: resumed at step {step}", file=sys.stderr)
    hs = dict(gap_min=args.gap_min, gap_max=args.gap_max, drop_goal=args.drop_goal, seed=args.seed)
    val_pairs = data.hindsight("validation", **{**hs, "drop_goal": 0.0}, epoch=0)
    vrng = np.random.default_rng(7)
    val_batches = [batch_tensors(data, "validation", val_pairs, vrng.integers(0, len(val_pairs["step"]), 256),
                                 cfg.history)
                   for _ in range(8)]
    # Every validation state where a move would step onto lava (up to 1024), with its goal.
    near = np.flatnonzero(data.lava_batch("validation", val_pairs, np.arange(len(val_pairs["step"]))).any(1))
    near = np.sort(vrng.permutation(near)[:1024])
    val_lava = ((*batch_tensors(data, "validation", val_pairs, near, cfg.history),
                 torch.from_numpy(data.lava_batch("validation", val_pairs, near))) if len(near) else None)
    print(f"train_policy: {len(near)} validation states beside lava", file=sys.stderr)
    val_keys = ["val_loss_goal", "val_acc_goal", "val_loss_nogoal", "val_acc_nogoal", "val_lava_mass"]
    if not args.export_only:  # an export leaves the training curve alone
        log, writer = open_log(out / "log.csv", ["step", "epoch", "loss", "acc", "samples_per_s", *val_keys,
                                                 "wall_s"], step)
    tty = sys.stderr.isatty()
    while step < args.steps and not args.export_only:
        pairs = data.hindsight("train", **hs, epoch=epoch)
        order = np.random.default_rng([args.seed, epoch]).permutation(len(pairs["step"]))
        n_play = args.batch - n_dagger
        while pos + n_play <= len(order) and step < args.steps:
            t0 = time.perf_counter()
            drng = np.random.default_rng([args.seed, 99, step])
            dagger_rows = (np.zeros(0, np.int64) if dagger is None else drng.integers(0, len(dagger), n_dagger)
                           if dagger_p is None else drng.choice(len(dagger), n_dagger, p=dagger_p))
            batch, rows_play, lava, after = mixed_batch(data, pairs, order[pos : pos + n_play], dagger,
                                                        dagger_rows, drng, cfg.history,
                                                        with_next=bool(args.decisive_weight))
            pos += n_play
            loss, acc = batch_loss(net, teacher, args.distill_guidance, args.dagger_labels, batch, rows_play, lava,
                                   args.lava_loss, args.inventory_weight, after, args.decisive_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            step += 1
            dt = time.perf_counter() - t0
            wall += dt
            row = {"loss": loss.item(), "acc": acc.item(), "sps": args.batch / dt}
            val = {}
            if step % args.validate_every == 0 or step == args.steps:
                val = validate(net, data, val_batches, val_lava)
            if step % 10 == 0 or val:
                writer.writerow([step, epoch, f"{row['loss']:.4f}", f"{row['acc']:.4f}", f"{row['sps']:.0f}",
                                 *(f"{val[k]:.4f}" if k in val else "" for k in val_keys),
                                 f"{wall:.1f}"])
                log.flush()
                eta = (args.steps - step) * wall / step
                msg = (f"step {step}/{args.steps} loss {row['loss']:.3f} acc {row['acc']:.3f} "
                       f"{row['sps']:.0f} samples/s ETA {eta / 60:.1f} min")
                if val:
                    msg += " | " + " ".join(f"{k} {v:.3f}" for k, v in val.items())
                print(("\r" if tty and not val else "") + msg, end="\n" if (val or not tty) else "", file=sys.stderr,
                      flush=True)
            if step % args.checkpoint_every == 0:
                tmp = ckpt.with_suffix(".tmp")
                torch.save({"model": net.state_dict(), "opt": opt.state_dict(), "step": step, "epoch": epoch,
                            "pos": pos, "wall": wall, "config": cfg.to_dict()}, tmp)
                os.replace(tmp, ckpt)
        if pos + n_play > len(order):
            epoch, pos = epoch + 1, 0
    round_to_half(net)
    final = validate(net, data, val_batches, val_lava)
    with torch.no_grad():
        net.eval()
        goals = torch.cat([net.embed_goal(b[1][b[3]]) for b in val_batches])
    # What a goal embedding looks like, for the `noise` baseline's random goals.
    final_stats = {"goal_embedding_std": float(goals.std()), "goal_embedding_mean_norm": float(goals.norm(dim=1).mean())}
    meta = {"command": (f"--fusion {cfg.fusion} --width {cfg.width} --goal-channels {cfg.goal_channels} --trunk {cfg.trunk} "
                        f"--hidden {cfg.hidden} --history {cfg.history} --steps {step} --batch {args.batch} --lr {args.lr} "
                        f"--gap-min {args.gap_min} --gap-max {args.gap_max} --drop-goal {args.drop_goal} --seed {args.seed}"), "steps": step, "batch": args.batch, "lr": args.lr, "threads": args.threads, "train_wall_s": round(wall, 1),
            "hindsight": hs, "validation": final, **final_stats, "data": display_path(args.data),
            "frames_train": int(sum(e.steps for e in data.episodes("train")))}
    if args.init:
        meta["command"] += f" --init {display_path(args.init)}"
        meta["init"] = display_path(args.init)
    if args.freeze_goal_encoder:
        meta["command"] += " --freeze-goal-encoder"
    if teacher is not None:
        meta["command"] += f" --distill-guidance {args.distill_guidance}"
        meta["distilled_guidance"] = args.distill_guidance
        if args.teacher:
            meta["command"] += f" --teacher {display_path(args.teacher)}"
            meta["teacher"] = display_path(args.teacher)
    if args.lava_loss:
        meta["command"] += f" --lava-loss {args.lava_loss}"
        meta["lava_loss"] = args.lava_loss
    if args.inventory_weight:
        meta["command"] += f" --inventory-weight {args.inventory_weight}"
        meta["inventory_weight"] = args.inventory_weight
    if args.decisive_weight:
        meta["command"] += f" --decisive-weight {args.decisive_weight}"
        meta["decisive_weight"] = args.decisive_weight
    if dagger is not None:
        meta["command"] += " --dagger-labels" if args.dagger_labels else ""
        meta["command"] += f" --dagger-share {args.dagger_share}"
        meta["command"] += f" --dagger-lava-weight {args.dagger_lava_weight}" if args.dagger_lava_weight != 1.0 else ""
        meta["command"] += " --dagger " + " ".join(display_path(r) for r in args.dagger)
        meta["dagger"] = {"init": display_path(args.init) if args.init else "scratch", "share": args.dagger_share,
                          "samples": len(dagger), "episodes": dagger.episodes,
                          "rounds": [display_path(r) for r in args.dagger],
                          "goal_encoder": "frozen" if args.freeze_goal_encoder else "trained",
                          "labels": args.dagger_labels or teacher is None}
    export(net, Path(args.export), meta, real_pairs(val_batches))
    print(f"train_policy: exported to {args.export}: {json.dumps(final)}", file=sys.stderr)


if __name__ == "__main__":
    main()
