"""Does the policy follow the Goal Generator better than the identity path? Chooses on validation,
reports on test.

    python -m coi_training.goal_generator_report select   # validation → models/weights/goal_generator.*
    python -m coi_training.goal_generator_report closed-loop --rollouts DIR   # training seeds → `chosen`
    python -m coi_training.goal_generator_report report   # test → docs/results/goal_generator.{md,json}

Both replay prepared triplets (``train_goal_generator prepare``: instructed triplets, imagined by
the committed `coi` Imaginator as imaginator-proc imagines) in Crafter and roll the PolicyNet out
for 2k steps with each goal: the true sub-goal's φ, the identity path φ(imagination), each trained
design's generated goal, and no goal; "reached" is the goal_reaching criterion (the true sub-goal's
position within 1 tile and its non-vital inventory). ``select`` keeps the design the policy
reaches most with, and the identity path unless a design beats it (the runtime's default follows
the card's ``chosen``); it exports the decoder and writes the golden vectors. ``closed-loop`` then
decides between the two paths in closed loop on training seeds (a ``coi dagger`` run of both rows
beside the expert, ``--rollouts``): the larger mean share of the expert over the tasks wins, and
becomes ``chosen``. ``report`` measures both paths on the test split.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import save_file

from .data import PlayData
from .goal_generator import GoalGenerator, GoalGeneratorConfig
from .goals import load_policy_net
from .imagination_data import Phrasings
from .imagination_report import goal_reaching, report_parser
from .tiles import Tokenizer
from .train_goal_generator import Pairs, policy_kl, run_root

DESIGNS = ("mse", "policy")


def load_design(design: str) -> tuple[GoalGenerator, dict]:
    state = torch.load(run_root() / design / "best.pt", weights_only=False)
    model = GoalGenerator(GoalGeneratorConfig(**state["config"]))
    model.load_state_dict(state["model"])
    return model.eval(), state


@torch.no_grad()
def offline(g: torch.Tensor, policy, pairs: Pairs, frames: np.ndarray, events: list[str]) -> dict:
    """φ-space MSE of the goal maps ``g`` and what the policy does with them on the
    observations: the KL from its action distribution under φ(true sub-goal) and how often its
    likeliest action is the same (overall and per event)."""
    feats = policy.encode_frame(torch.from_numpy(frames))
    best = policy.act(feats, pairs.goal).argmax(-1)
    same = (policy.act(feats, g).argmax(-1) == best).numpy()
    return {"mse": F.mse_loss(g, pairs.goal).item(), "policy_kl": policy_kl(policy, feats, pairs.goal, g).item(),
            "agreement": float(same.mean()),
            "agreement_by_event": {events[e]: float(same[pairs.event == e].mean()) for e in np.unique(pairs.event)}}


def measure(args, split: str, models: dict[str, GoalGenerator | None]) -> dict:
    data = PlayData(args.data)
    weights = Path(args.weights)
    tok = Tokenizer.load(weights / "tiles.safetensors")
    phr = Phrasings(data, weights)
    pairs = Pairs(split, phr)
    policy = load_policy_net(weights / "policy_net.safetensors")
    cache = data.frames(split)
    frames = np.asarray(cache.frames[cache.rows(pairs.episode, pairs.obs_step)])
    with torch.no_grad():
        goals = {name: pairs.imagined if m is None else m.decode(pairs.imagined, pairs.frame, pairs.text)
                 for name, m in models.items()}
        # The no-goal policy beside them: a goal can be worse than none.
        offline_rows = {name: offline(g, policy, pairs, frames, data.event_names)
                        for name, g in {**goals, "no goal": torch.zeros_like(pairs.goal)}.items()}
    out = {"split": split, "pairs": len(pairs), "offline": offline_rows}
    out["goal_reaching"] = goal_reaching(data, tok, pairs, {}, weights, args.starts, args.seed,
                                         goal_maps={name: (lambda r, g=g: g[r : r + 1]) for name, g in goals.items()})
    for name, q in out["offline"].items():
        print(f"{split} {name}: MSE {q['mse']:.4f} policy KL {q['policy_kl']:.4f} agreement {q['agreement']:.3f} "
              f"reached {out['goal_reaching'][name]['reached']:.3f}", file=sys.stderr)
    return out


def select(args) -> None:
    loaded = {d: load_design(d) for d in DESIGNS}
    models = {"identity": None, **{f"cvae-{d}": m for d, (m, _) in loaded.items()}}
    out = measure(args, "validation", models)
    reached = {name: out["goal_reaching"][name]["reached"] for name in models}
    # The identity path unless a design reaches more; between designs, the better reach.
    chosen = max(models, key=lambda n: (reached[n], n == "identity"))
    weights = Path(args.weights)
    best = max(DESIGNS, key=lambda d: reached[f"cvae-{d}"])
    model, state = loaded[best]
    runs = {d: json.loads((run_root() / d / "run.json").read_text()) for d in DESIGNS}
    card = {"config": state["config"], "design": best, "selected_step": state["step"], "chosen": chosen,
            "selection": {"split": "validation", "rule": "the most goals reached; the identity path on ties",
                          "starts": args.starts, "seed": args.seed, **out},
            "runs": runs}
    export(model, weights, card)
    old = weights / "goal_generator.json"
    if old.exists() and "latency_ms" in (previous := json.loads(old.read_text())):
        card["latency_ms"] = previous["latency_ms"]  # measured by the example, entered by hand
    (weights / "goal_generator.json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"chosen: {chosen} (validation reached {reached})", file=sys.stderr)


CLOSED_LOOP_COMMAND = ("coi dagger --out runs/goal-path/select --methods expert,coi-goal-generator,coi-identity "
                       "--seeds 20 --offset 40 --steps 500 --every 10")
CLOSED_LOOP_RULE = ("the larger mean share of the expert's units over the five tasks on the same training seeds "
                    "(fixed before the run)")


def shares(rollouts: Path, rows: dict[str, str]) -> dict:
    """Per goal path: its units as a share of the expert's on the same seeds, per task and their
    mean, from a ``coi dagger`` run (``rows``: goal path → the run's method slug)."""
    cells = {(c["task"], c["method"]): c for c in json.loads((rollouts / "eval.json").read_text())}
    tasks = sorted({task for task, _ in cells}, key=[c["task"] for c in cells.values()].index)
    out = {}
    for path, slug in rows.items():
        per = {t: cells[(t, slug)]["mean"] / cells[(t, "expert")]["mean"] for t in tasks}
        out[path] = {"method": slug, "units": {t: cells[(t, slug)]["mean"] for t in tasks},
                     "share": per, "mean_share": float(np.mean(list(per.values())))}
    out["expert"] = {t: cells[(t, "expert")]["mean"] for t in tasks}
    return out


def closed_loop(args) -> None:
    weights = Path(args.weights)
    card = json.loads((weights / "goal_generator.json").read_text())
    rows = dict(pair.split("=") for pair in args.rows.split(","))
    config = json.loads((Path(args.rollouts) / "config.json").read_text())
    table = shares(Path(args.rollouts), rows)
    paths = [p for p in rows]
    chosen = max(paths, key=lambda p: table[p]["mean_share"])
    card["chosen"] = "identity" if chosen == "identity" else f"cvae-{card['design']}"
    card["closed_loop"] = {"rule": CLOSED_LOOP_RULE, "seeds": config["seeds"], "first_seed": config["first_seed"],
                           "steps": config["steps"], "every": config["every"], "command": args.command,
                           "rows": rows, **table}
    (weights / "goal_generator.json").write_text(json.dumps(card, indent=2) + "\n")
    test = Path(args.out) / "goal_generator.json"  # the last `report`'s test figures, for the card
    if test.exists():
        out = json.loads(test.read_text())
        (weights / "goal_generator.md").write_text(model_card(card, out))
        (Path(args.out) / "goal_generator.md").write_text(markdown(out, card))
    means = ", ".join(f"{p} {table[p]['mean_share']:.3f}" for p in paths)
    print(f"chosen: {card['chosen']} (mean share of the expert: {means})", file=sys.stderr)


def export(model: GoalGenerator, weights: Path, card: dict) -> None:
    """The decoder as float16 values, and golden vectors from those very values."""
    save_file({k: v.detach().half().contiguous() for k, v in model.exported_state().items()},
              str(weights / "goal_generator.safetensors"))
    with torch.no_grad():
        for v in model.exported_state().values():
            v.copy_(v.half().float())
        g = torch.Generator().manual_seed(0)
        dim = model.cfg.goal_dim
        imagined, frame = torch.randn(3, dim, generator=g), torch.randn(3, dim, generator=g)
        text = F.normalize(torch.randn(3, model.cfg.text_dim, generator=g), dim=1)
        save_file({"imagined": imagined, "frame": frame, "text": text,
                   "goal": model.decode(imagined, frame, text).contiguous()},
                  str(weights / "goal_generator.golden.safetensors"))
    card["params_exported"] = sum(v.numel() for v in model.exported_state().values())


def report(args) -> None:
    weights = Path(args.weights)
    card = json.loads((weights / "goal_generator.json").read_text())
    model, _ = load_design(card["design"])
    out = measure(args, args.split, {"identity": None, f"cvae-{card['design']}": model})
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "goal_generator.json").write_text(json.dumps(out, indent=2) + "\n")
    card["test"] = {"split": args.split, "starts": args.starts, "seed": args.seed,
                    "reached": {n: v["reached"] for n, v in out["goal_reaching"].items() if isinstance(v, dict)}}
    (weights / "goal_generator.json").write_text(json.dumps(card, indent=2) + "\n")
    (dest / "goal_generator.md").write_text(markdown(out, card))
    (weights / "goal_generator.md").write_text(model_card(card, out))
    print((dest / "goal_generator.md").read_text())


def table(out: dict) -> list[str]:
    g = out["goal_reaching"]
    rows = ["| goal | reached | 95% | φ MSE | policy KL | action agreement |", "|---|---|---|---|---|---|"]
    for name in g:
        if not isinstance(g[name], dict):
            continue
        q = out["offline"].get(name)
        extra = f"{q['mse']:.4f} | {q['policy_kl']:.4f} | {q['agreement']:.3f}" if q else "— | — | —"
        rows.append(f"| {name} | {g[name]['reached']:.3f} | {g[name]['ci95']} | {extra} |")
    return rows


def event_table(out: dict) -> list[str]:
    names = list(out["offline"])
    events = list(out["offline"][names[0]]["agreement_by_event"])
    rows = ["| event | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for e in events:
        rows.append(f"| {e} | " + " | ".join(f"{out['offline'][n]['agreement_by_event'][e]:.3f}" for n in names) + " |")
    return rows


def markdown(out: dict, card: dict) -> str:
    sel = card["selection"]
    return "\n".join([
        f"# Goal Generator ({out['split']} split)", "",
        f"PolicyNet goal reaching from {out['goal_reaching']['no goal']['starts']} instructed triplets' observations of the "
        f"{out['split']} split, replayed in Crafter (reaching the true sub-goal's state within 2k steps, 95% Wilson "
        "intervals), with the goal each path gives for the committed `coi` imagination; offline, over all "
        f"{out['pairs']:,} prepared triplets at the observation: the goal map's MSE to φ(true sub-goal), the KL from the "
        "policy's action distribution under φ(true sub-goal), and how often its likeliest action is the same. "
        "Produced by `python -m coi_training.goal_generator_report report`.", "",
        *table(out), "",
        "Action agreement with φ(true sub-goal)'s likeliest action, per event:", "",
        *event_table(out), "",
        f"Chosen: **{card['chosen']}** ({'validation, then closed loop on training seeds (the model card)' if 'closed_loop' in card else 'validation'}). "
        f"The validation split ({sel['starts']} starts, `select`):", "",
        *table(sel), ""])


def latency(card: dict) -> str:
    """The `coi` producer's cost per imagination with the Goal Generator, from the card's
    ``latency_ms`` (the imagination_latency example's figures, entered after a run of it)."""
    lat = card.get("latency_ms")
    if not lat:
        return "not measured yet"
    return (f"imagination + goal through the Goal Generator, p50 {lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms "
            f"on one core (`{lat['command']}`; without it, p50 {lat['identity_p50']:.1f} ms in the Imaginator's card)")


def closed_loop_lines(card: dict) -> str:
    """The card's closed-loop selection on training seeds, when it ran."""
    loop = card.get("closed_loop")
    if not loop:
        return ""
    tasks = list(loop["expert"])
    paths = [p for p in loop["rows"]]
    rows = ["| goal path (row) | " + " | ".join(tasks) + " | mean share |", "|---" * (len(tasks) + 2) + "|",
            "| expert | " + " | ".join(f"{loop['expert'][t]:.2f}" for t in tasks) + " | 1 |"]
    for p in paths:
        r = loop[p]
        rows.append(f"| {p} (`{r['method']}`) | " + " | ".join(f"{r['units'][t]:.2f} ({r['share'][t]:.0%})" for t in tasks)
                    + f" | {r['mean_share']:.3f} |")
    return (f"""
- **Then in closed loop on training seeds** (the validation margin above lies inside its 95% intervals): both
  paths with the committed PolicyNet, {loop['seeds']} seeds from {loop['first_seed']} (the DAgger range), {loop['steps']}
  steps, a new goal every {loop['every']} frames, beside the expert (`{loop['command']}`, then
  `python -m coi_training.goal_generator_report closed-loop --rollouts <that folder>`); rule: {loop['rule']}.

""" + "\n".join(rows) + "\n")


def model_card(card: dict, out: dict) -> str:
    c, run = card["config"], card["runs"][card["design"]]
    sel = card["selection"]
    chosen = card["chosen"]
    verdict = ("the `coi` producer gives the policy the generated goal" if chosen != "identity" else
               "the `coi` producer keeps the identity path; the generated goal is there for comparison "
               "(`coi eval --methods coi-goal-generator`; `goal_generator = \"cvae\"` under a task file's `[imaginator]`)")
    return f"""# Goal Generator (`goal_generator.safetensors`)

The paper's CVAE from (imagination, current frame, instruction) to the PolicyNet's goal, on the
tile grid: φ(imagination) and φ(current frame) (12×9×9 maps of the PolicyNet's goal encoder) and
the instruction's MiniLM embedding (through `text`, {c['text_channels']} channels broadcast over the grid) →
{c['layers']} 3×3 convolutions of width {c['width']} → a correction added to φ(imagination). z = 0 at inference
(the prior's mean); only `text` and `decoder` are stored ({card['params_exported']:,} parameters, float16
values). Architecture: `training/coi_training/goal_generator.py` = `models/src/goal_generator.rs`.

- **Data** (`python -m coi_training.train_goal_generator prepare`): {run['train_pairs']:,} Goal Drift triplets of
  the train split, balanced by event, each imagined by the committed `coi` Imaginator as
  imaginator-proc imagines it; the target is φ(true sub-goal).
- **Designs** (batches of {run['batch']}, lr {run['lr']}, β = {run['beta']}): `mse`: reconstruction of
  φ(true sub-goal) + β·KL; `policy`: the same + {card['runs']['policy']['policy_weight']} × the KL from
  π(· | frame, φ(true sub-goal)) to π(· | frame, generated goal) on the expert's frames between the
  observation and the sub-goal (the PolicyNet frozen). Steps, and their time on this machine
  ({run['threads']} threads): {', '.join(f"`{d}` {r['steps']} steps, {r['train_s'] / 60:.1f} min" for d, r in card['runs'].items())}.
  Commands: {'; '.join(f"`{r['command']}`" for r in card['runs'].values())}.
- **Checkpoint**: per design, the step with the lowest validation policy KL (stored: `{card['design']}`,
  step {card['selected_step']}).
- **Selection**, first on validation ({sel['starts']} instructed starts, `python -m coi_training.goal_generator_report
  select`, rule: {sel['rule']}):

{chr(10).join(table(sel))}
{closed_loop_lines(card)}
  Chosen: **{chosen}**; {verdict}.

- **Test split** (`python -m coi_training.goal_generator_report report`, reported only):

{chr(10).join(table(out))}

- **Latency**: {latency(card)}.
- **Parity**: `goal_generator.golden.safetensors` (seeded inputs → PyTorch's goal);
  `cargo test -p coi-models --test parity` checks candle against it.
"""


def main() -> None:
    ap = report_parser(__doc__, None, None, 200, modes=("select", "closed-loop", "report"))
    ap.add_argument("--seed", type=int, default=0, help="goal-reaching starts and action sampling")
    ap.add_argument("--rollouts", help="closed-loop: a `coi dagger` folder with both goal paths and the expert")
    ap.add_argument("--rows", default="identity=coi-identity,cvae=coi-goal-generator",
                    help="closed-loop: goal path=the rollouts' method slug, for each path")
    ap.add_argument("--command", default=CLOSED_LOOP_COMMAND, help="closed-loop: the command that made --rollouts")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    {"select": select, "closed-loop": closed_loop, "report": report}[args.mode](args)


if __name__ == "__main__":
    main()
