"""How good are `latent-diffusion`'s imaginations, next to `coi` and copying the frame?

    python -m coi_training.latent_report select   # validation: sampling → latent_diffusion.json
    python -m coi_training.latent_report report   # test: docs/results/latent_diffusion.{md,json,png}

``select`` tries DDIM steps and the two guidance scales on instructed validation triplets and
writes the best (mean of the changed / unchanged next-event accuracies; within 0.01 of it, the
fewest steps) into the card as ``sampling``. ``report`` measures it on a seeded sample of the test split (a sample: 30 UNet
passes per imagination do not fit the whole split on two cores), with `coi` (its card's
decoding) and copy on the very same triplets, per event, and the PolicyNet's goal reaching
when fed each imagination; plus a contact sheet (frame | latent-diffusion | coi | true sub-goal).
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file

from .data import PlayData
from .imagination_data import Phrasings, copy_quality, latent_quality, load_triplets, quality
from .imagination_report import goal_reaching, load_net, report_parser, run
from .latent_diffusion import LatentDiffusion, LatentDiffusionConfig, imagine, to_pixels, to_unit
from .tiles import WORLD_TILES, Tokenizer, light
from .train_latent_diffusion import noise_for, score, unlit

REPO = Path(__file__).resolve().parents[2]
TIE = 0.01  # scores this close are a tie on a few hundred triplets; the cheaper sampling wins


def load_model(weights: Path) -> tuple[LatentDiffusion, dict]:
    card = json.loads((weights / "latent_diffusion.json").read_text())
    net = LatentDiffusion(LatentDiffusionConfig.from_dict(card["config"]))
    net.load_state_dict({k: v.float() for k, v in load_file(str(weights / "latent_diffusion.safetensors")).items()})
    return net.eval(), card


def imagine_all(net: LatentDiffusion, tok: Tokenizer, trip, text: np.ndarray, how: dict, batch: int = 250) -> np.ndarray:
    frames = unlit(tok, trip.cur)
    out = []
    for i in range(0, len(trip), batch):
        j = min(i + batch, len(trip))
        out.append(imagine(net, frames[i:j], text[i:j], trip.k[i:j], how["steps"], how["text_scale"],
                           how["image_scale"], noise_for(net.cfg, i, j - i)))
        print(f"\rimagining {j}/{len(trip)}", end="", file=sys.stderr)
    print(file=sys.stderr)
    return np.concatenate(out)


def lit(frame_unlit: np.ndarray, mode: tuple[float, bool]) -> np.ndarray:
    """An unlit frame with its world view lit by ``mode`` (the runtime's ``light_world``)."""
    out = frame_unlit.copy()
    if mode != (1.0, False):
        out[:49, :63] = light(out[:49, :63], *mode)
    return out


def select(args) -> None:
    data = PlayData(args.data)
    weights = Path(args.weights)
    tok = Tokenizer.load(weights / "tiles.safetensors")
    net, card = load_model(weights)
    phr = Phrasings(data, weights)
    val = load_triplets(data, "validation")
    val = val.take(np.random.default_rng(2).permutation(np.flatnonzero(val.instructed))[: args.size])
    text = phr.emb[phr.draw(val.event, np.random.default_rng(0))]
    rows = []

    def measure(how: dict) -> None:
        t0 = time.perf_counter()
        q = latent_quality(tok, val, imagine_all(net, tok, val, text, how), data.event_names)
        rows.append((score(q), how, q))
        print(f"{how}: score {score(q):.4f} changed {q['next_event_changed']:.3f} unchanged "
              f"{q['next_event_unchanged']:.3f} shift {q['shift_accuracy']:.3f} tiles {q['tile_accuracy']:.3f} "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr)

    for steps in (5, 10, 20):
        measure({"steps": steps, "text_scale": 1.0, "image_scale": 1.0})
    # The fewest steps within 0.01 of the best (noise on a few hundred triplets): every step
    # costs the runtime up to three UNet passes.
    top = max(r[0] for r in rows)
    best_steps = min(h["steps"] for s_, h, _ in rows if s_ >= top - TIE)
    for ts, im in itertools.product((2.0, 4.0), (1.0, 1.5)):
        measure({"steps": best_steps, "text_scale": ts, "image_scale": im})
    top = max(r[0] for r in rows)
    best = min((r for r in rows if r[0] >= top - TIE), key=lambda r: (r[1]["steps"], -r[0]))
    card["sampling"] = best[1]
    card["sampling_selection"] = {
        "split": "validation", "triplets": len(val), "subset": "instructed",
        "rule": f"the best mean of the changed / unchanged next-event accuracies; within {TIE} of it, the fewest steps",
        "tried": [{**h, "score": round(s, 4), "next_event_changed": round(q["next_event_changed"], 4),
                   "next_event_unchanged": round(q["next_event_unchanged"], 4)} for s, h, q in rows]}
    (weights / "latent_diffusion.json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"selected {best[1]} (validation score {best[0]:.4f})", file=sys.stderr)


def contact_sheet(tok, trip, ld: np.ndarray, coi_tokens: np.ndarray, texts: list[str], path: Path) -> None:
    from PIL import Image, ImageDraw

    scale, gap, label = 2, 6, 14
    side = 64 * scale
    sheet = Image.new("RGB", (4 * side + 5 * gap, len(trip) * (side + label + gap) + gap), (32, 32, 32))
    draw = ImageDraw.Draw(sheet)
    for i in range(len(trip)):
        y = gap + i * (side + label + gap)
        frames = [tok.decode(trip.cur[i : i + 1])[0], ld[i], tok.decode(coi_tokens[i : i + 1])[0],
                  tok.decode(trip.goal[i : i + 1])[0]]
        draw.text((gap, y), f"{texts[i]!r}  k={int(trip.k[i])}", fill=(230, 230, 230))
        for c, f in enumerate(frames):
            sheet.paste(Image.fromarray(f).resize((side, side), Image.NEAREST), (gap + c * (side + gap), y + label))
    sheet.save(path)


def report(args) -> None:
    data = PlayData(args.data)
    weights = Path(args.weights)
    tok = Tokenizer.load(weights / "tiles.safetensors")
    net, card = load_model(weights)
    coi, coi_card = load_net(weights)
    phr = Phrasings(data, weights)
    test_all = load_triplets(data, args.split)
    rows = np.sort(np.random.default_rng(3).choice(len(test_all), size=min(args.size, len(test_all)), replace=False))
    test = test_all.take(rows)
    instructed = np.flatnonzero(test.instructed)
    text_rows = phr.draw(test.event, np.random.default_rng(0))
    text = phr.emb[text_rows]
    how = card["sampling"]
    t0 = time.perf_counter()
    ld = imagine_all(net, tok, test, text, how)
    ld_s = time.perf_counter() - t0
    r = run(coi, tok, test, text, coi_card["decoding"])
    coi_tokens = tok.draw_inventory(np.concatenate([r["world"], test.cur[:, WORLD_TILES:]], 1), r["inventory"])
    out: dict = {"split": args.split, "sample": len(test), "of": len(test_all), "sample_seed": 3,
                 "instructed_triplets": int(len(instructed)), "sampling": how, "coi_decoding": coi_card["decoding"],
                 "imagine_s_per_triplet_torch_2_threads": round(ld_s / len(test), 4)}
    # What the VAE alone costs: the current frame through encoder and decoder, read the same way.
    with torch.no_grad():
        frames = unlit(tok, test.cur)
        through = np.concatenate([to_pixels(net.decode(net.encode(to_unit(frames[i : i + 500]))))
                                  for i in range(0, len(test), 500)])
    for subset, idx in (("all", np.arange(len(test))), ("instructed", instructed)):
        t = test.take(idx)
        out[subset] = {
            "latent-diffusion": latent_quality(tok, t, ld[idx], data.event_names),
            "copy through the VAE": latent_quality(tok, t, through[idx], data.event_names),
            "coi": quality(tok, t, r["world"][idx], r["shift"][idx], r["inventory"][idx], data.event_names),
            "copy": copy_quality(tok, t, data.event_names)}
    ins = test.take(instructed)
    out["goal_reaching"] = goal_reaching(
        data, tok, ins, {"latent-diffusion": lambda i, mode: lit(ld[instructed[i]], mode),
                         "coi": lambda i, mode: tok.decode(coi_tokens[instructed[i] : instructed[i] + 1], mode)[0]},
        weights, args.starts, 0)
    dest = Path(args.out)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "latent_diffusion.json").write_text(json.dumps(out, indent=2) + "\n")
    rng = np.random.default_rng(4)
    pick = np.array([rng.choice(np.flatnonzero(test.event == e)) for e in np.unique(test.event)])
    contact_sheet(tok, test.take(pick), ld[pick], coi_tokens[pick], [phr.texts[j] for j in text_rows[pick]],
                  dest / "latent_diffusion.png")
    (dest / "latent_diffusion.md").write_text(markdown(out))
    write_card(weights, card, out)
    print((dest / "latent_diffusion.md").read_text())


def write_card(weights: Path, card: dict, out: dict) -> None:
    """``latent_diffusion.md``: what the weights are, how they were trained and chosen, what they score."""
    c, q, qc, cp = card["config"], out["all"]["latent-diffusion"], out["all"]["coi"], out["all"]["copy"]
    qi = out["instructed"]["latent-diffusion"]
    v = card["vae_validation"]
    latency = card.get("latency_ms")
    lat = (f"p50 {latency['p50']:.1f} ms, p99 {latency['p99']:.1f} ms per imagination + φ on one core "
           f"(`{latency['command']}`)" if latency else "not measured yet")
    g = out["goal_reaching"]
    text = f"""# `latent-diffusion` Imaginator (`latent_diffusion.safetensors`)

The paper's own Imaginator design at this machine's scale, the reference row for `coi`
(`training/coi_training/latent_diffusion.py` = `models/src/latent_diffusion.rs`): a VAE maps a
64×64 unlit frame (the tile tokenizer's, so lighting is factored out for both Imaginators) to a
{c['latent']}×16×16 latent; a latent UNet (widths {c['unet_widths']}, self- and cross-attention at 8² and
4²) denoises the sub-goal's latent with the current latent concatenated to its input
(InstructPix2Pix) and cross-attends to the same conditions as `coi`: the instruction
(all-MiniLM-L6-v2 → {c['text_tokens']} tokens), the horizon k and `instructed`. ε-prediction,
{c['timesteps']}-step scaled-linear schedule, DDIM, dual classifier-free guidance (text, image,
both dropped 5% each in training). Parameters: VAE {card['params']['vae']:,}, UNet
{card['params']['unet']:,} (stored as float16 values). The Goal Generator is the identity path
(the PolicyNet's φ of the imagined frame, lit as the current one: imaginator-proc's
`latent-diffusion` producer).

- **Data**: `{card['data']}`, the same {card['train_triplets']:,} Goal Drift train triplets as
  `coi` (k ∈ {card['horizons']}), balanced by event.
- **Command**: `training/latent_diffusion.sh` (`python -m coi_training.train_latent_diffusion
  {card['command']}`): VAE {card['vae_wall_s'] / 60:.0f} min, UNet {card['unet_wall_s'] / 60:.0f} min of step
  time on {card['threads']} threads of this machine (`coi` had 63 min).
- **VAE** (validation frames): MSE {v['mse']:.5f} in [−1, 1] units; {v['tokens_exact']:.1%} of
  frames read back by the tokenizer as exactly their 81 tokens.
- **Checkpoint**: step {card['selected_step']}: {card['checkpoint_selection']['rule']}.
- **Sampling**: {card.get('sampling')}, chosen on the validation split (`python -m
  coi_training.latent_report select`; every setting tried is in `latent_diffusion.json`).
- **Test split** ({out['sample']:,} of {out['of']:,} triplets sampled, `python -m coi_training.latent_report
  report`, details in `docs/results/latent_diffusion.md`), `coi` and copy on the same triplets:

  | triplets | imaginator | next event, changed | unchanged | all | displacement | tiles in both views |
  |---|---|---|---|---|---|---|
  | all | latent-diffusion | {q['next_event_changed']:.3f} | {q['next_event_unchanged']:.3f} | {q['next_event']:.3f} | {q['shift_accuracy']:.3f} | {q['tile_accuracy']:.3f} |
  | all | coi | {qc['next_event_changed']:.3f} | {qc['next_event_unchanged']:.3f} | {qc['next_event']:.3f} | {qc['shift_accuracy']:.3f} | {qc['tile_accuracy']:.3f} |
  | all | copy | 0 | 1 | {cp['next_event']:.3f} | {cp['shift_accuracy']:.3f} | {cp['tile_accuracy']:.3f} |
  | instructed | latent-diffusion | {qi['next_event_changed']:.3f} | {qi['next_event_unchanged']:.3f} | {qi['next_event']:.3f} | {qi['shift_accuracy']:.3f} | {qi['tile_accuracy']:.3f} |

  PolicyNet goal reaching from {g['no goal']['starts']} instructed observations: true sub-goal
  {g['true sub-goal']['reached']:.2f}, latent-diffusion {g['latent-diffusion']['reached']:.2f}, coi
  {g['coi']['reached']:.2f}, no goal {g['no goal']['reached']:.2f}.
- **Latency**: {lat}; the target is ≤ 150 ms (`coi`: about 40 ms). Each DDIM step runs the UNet
  on a batch of two (text guidance) or three (dual guidance).
- **What it shows**: with the same data, conditions and a similar budget, the continuous
  latents lose to tile tokens on every metric, and most of the loss is already in the VAE
  (`copy through the VAE` in `docs/results/latent_diffusion.md`: its blur costs a tenth of the
  unchanged inventories and a twentieth of the tiles before any diffusion); the imaginations
  are blurred and invent water and stone where the frame has none (the contact sheet).
- **Parity**: `latent_diffusion.golden.safetensors` (validation frames → PyTorch's latents, decoded
  frames, one UNet output and the imagined frames, unguided and guided, from stored noise);
  `cargo test -p coi-models --test parity` checks candle against it.
"""
    (weights / "latent_diffusion.md").write_text(text)


def markdown(out: dict) -> str:
    def cell(v):
        return "—" if v is None else f"{v:.3f}"

    names = ("latent-diffusion", "coi", "copy", "copy through the VAE")
    rows = [f"# `latent-diffusion` against `coi` ({out['split']} split, {out['sample']:,} of {out['of']:,} Goal Drift triplets)", "",
            f"Produced by `python -m coi_training.latent_report report` (a seeded sample; every row on the same "
            f"triplets and phrasings). latent-diffusion samples {out['sampling']}, coi decodes {out['coi_decoding']}, "
            "both chosen on the validation split. Metrics as in `imagination.md`; latent-diffusion's imagined "
            "frame is read by the tile tokenizer (nearest code per tile: a slot it cannot read counts as wrong) "
            "and its displacement is the shift that best aligns the current view with the imagined one. "
            "*Copy through the VAE*: the current frame encoded and decoded, read the same way: what the "
            "autoencoder alone costs.", "",
            "| triplets | imaginator | next event, changed | unchanged | all | shift | tiles |", "|---|---|---|---|---|---|---|"]
    for subset in ("all", "instructed"):
        for name in names:
            q = out[subset][name]
            rows.append(f"| {subset} | {name} | {cell(q['next_event_changed'])} | {cell(q['next_event_unchanged'])} | "
                        f"{cell(q['next_event'])} | {cell(q['shift_accuracy'])} | {cell(q['tile_accuracy'])} |")
    rows += ["", "Per event, all sampled triplets (changed / unchanged next-event accuracy, then tiles):", "",
             "| event | triplets | latent-diffusion | coi | copy tiles | latent-diffusion tiles | coi tiles |",
             "|---|---|---|---|---|---|---|"]
    for ev, q in out["all"]["latent-diffusion"]["events"].items():
        c, p = out["all"]["coi"]["events"][ev], out["all"]["copy"]["events"][ev]
        rows.append(f"| {ev} | {q['triplets']} | {cell(q.get('next_event_changed'))} / {cell(q.get('next_event_unchanged'))} | "
                    f"{cell(c.get('next_event_changed'))} / {cell(c.get('next_event_unchanged'))} | {cell(p['tile_accuracy'])} | "
                    f"{cell(q['tile_accuracy'])} | {cell(c['tile_accuracy'])} |")
    g = out["goal_reaching"]
    rows += ["", f"PolicyNet goal reaching from {g['no goal']['starts']} instructed sampled triplets' observations "
             "(replayed in Crafter; reaching the true sub-goal's state within 2k steps; 95% Wilson intervals):", "",
             "| goal | reached | 95% |", "|---|---|---|"]
    for name in ("true sub-goal", "latent-diffusion", "coi", "no goal"):
        rows.append(f"| {name} | {g[name]['reached']:.3f} | {g[name]['ci95']} |")
    rows += ["", "![contact sheet](latent_diffusion.png)", "",
             "Contact sheet: frame | latent-diffusion | coi | true sub-goal, one sampled triplet per event.", ""]
    return "\n".join(rows)


def main() -> None:
    args = report_parser(__doc__, None, "triplets (default: 400 select, 2000 report)", 100).parse_args()
    args.size = args.size or (400 if args.mode == "select" else 2000)
    torch.set_num_threads(args.threads)
    select(args) if args.mode == "select" else report(args)


if __name__ == "__main__":
    main()
