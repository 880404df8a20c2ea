"""Goal Drift triplets as tile tokens, and the Imaginator's quality metrics.

Reads the token caches that ``coi_training.tokenize_play`` writes beside the frame caches.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from safetensors.numpy import load_file

from .data import DatasetError, PlayData, load_episode_arrays, phrasings
from .tiles import ITEMS, MAX_COUNT, PLAYER, WORLD_TILES, Tokenizer

# The inventory item whose count shows an instruction event in a frame (explore has none: its
# imagination is judged by the displacement).
EVENT_ITEM = {"collect_drink": "drink", "collect_sapling": "sapling", "collect_stone": "stone",
              "collect_wood": "wood", "eat_cow": "food", "make_wood_pickaxe": "wood_pickaxe",
              "place_stone": "stone", "place_table": "wood"}


@dataclass
class Triplets:
    """Goal Drift triplets of one split with everything the Imaginator needs, row-aligned."""

    cur: np.ndarray  # [N, 81] tokens of the observation
    goal: np.ndarray  # [N, 81] tokens of the true sub-goal
    shift: np.ndarray  # [N, 2] (dx, dy) of the player between them
    goal_inventory: np.ndarray  # [N, 16] the sub-goal's counts (clamped at 9)
    cur_inventory: np.ndarray  # [N, 16]
    event: np.ndarray  # [N] event index (PlayData.event_names)
    k: np.ndarray  # [N] steps between them
    drift: np.ndarray  # [N] drift index (−1 ends at the event)
    episode: np.ndarray  # [N] episode index (PlayData.episode_list)
    obs_step: np.ndarray  # [N] step of the observation in its episode
    # [N] the expert was following the triplet's instruction at the observation (the
    # instruction in force is one of the event's phrasings); otherwise the event came about
    # while it did something else (wood for a pickaxe, drink when thirsty).
    instructed: np.ndarray

    def __len__(self) -> int:
        return len(self.event)

    def take(self, rows: np.ndarray) -> "Triplets":
        return Triplets(**{k: v[rows] for k, v in self.__dict__.items()})


def load_triplets(data: PlayData, split: str, variant: str = "goal_drift") -> Triplets:
    cache = data.frames(split)
    tiles = np.load(data.root / "cache" / f"{split}-tiles.npz")
    t = data.triplets(variant, split)
    keep = cache.has(t["episode"])
    t = {k: v[keep] for k, v in t.items()}
    obs = cache.rows(t["episode"], t["obs"])
    goal = cache.rows(t["episode"], t["goal"])
    tok, pos, inv = tiles["tokens"].astype(np.int64), tiles["player_pos"].astype(np.int64), tiles["inventory"]
    inv = np.minimum(inv, MAX_COUNT).astype(np.int64)
    instructed = instructed_at(data, t["episode"], t["obs"], t["event"])
    return Triplets(instructed=instructed, cur=tok[obs], goal=tok[goal], shift=pos[goal] - pos[obs], goal_inventory=inv[goal],
                    cur_inventory=inv[obs], event=t["event"].astype(np.int64), k=t["k"].astype(np.int64),
                    drift=t["drift"].astype(np.int64), episode=t["episode"].astype(np.int64),
                    obs_step=t["obs"].astype(np.int64))


def event_in_force(data: PlayData, episode: np.ndarray, step: np.ndarray) -> np.ndarray:
    """The event whose phrasing is the instruction in force at each (episode, step); None where
    the instruction is no event's."""
    events_of = {text: name for name, d in phrasings().items() for k in ("train", "held_out") for text in d.get(k, [])}
    out = np.full(len(episode), None, object)
    for ep in np.unique(episode):
        e = data.episode_list[ep]
        folder = data.root / e.path
        try:
            texts = json.loads((folder / "meta.json").read_text())["instructions"]
        except (OSError, ValueError, KeyError) as err:
            raise DatasetError(f"{folder / 'meta.json'}: {err}") from err
        ids = load_episode_arrays(folder, ("instruction_id",))["instruction_id"]
        rows = np.flatnonzero(episode == ep)
        out[rows] = [events_of.get(texts.get(str(int(i)), "")) for i in ids[step[rows]]]
    return out


def instructed_at(data: PlayData, episode: np.ndarray, step: np.ndarray, event: np.ndarray) -> np.ndarray:
    """Whether the instruction in force at (episode, step) is a phrasing of ``event``."""
    names = event_in_force(data, episode, step)
    return np.array([n == data.event_names[ev] for n, ev in zip(names, event)], bool)


class Phrasings:
    """Sentence embeddings of every phrasing (``models/weights/instruction_embeddings``), or with
    ``states`` MiniLM's token states of each, zero-padded to the longest: ``emb`` [N, L, 384]
    (what an Imaginator with ``text_conditioning = "goal_queries"`` reads)."""

    def __init__(self, data: PlayData, weights_dir, states: bool = False):
        import json
        from pathlib import Path

        rows = json.loads((Path(weights_dir) / "instruction_embeddings.json").read_text())
        if states:
            from .text_encoder import MiniLM

            model = MiniLM()
            per = [model.states(r["text"]).numpy() for r in rows]
            self.emb = np.zeros((len(per), max(len(p) for p in per), per[0].shape[1]), np.float32)
            for i, p in enumerate(per):
                self.emb[i, : len(p)] = p
        else:
            emb = load_file(str(Path(weights_dir) / "instruction_embeddings.safetensors"))["embeddings"]
            self.emb = emb.astype(np.float32)
        self.by_event: dict[tuple[int, bool], np.ndarray] = {}
        for i, name in enumerate(data.event_names):
            for held in (False, True):
                ids = [j for j, r in enumerate(rows) if r["event"] == name and r["held_out"] == held]
                if ids:
                    self.by_event[(i, held)] = np.array(ids)
        self.texts = [r["text"] for r in rows]

    def draw(self, events: np.ndarray, rng: np.random.Generator, held_out: bool = False) -> np.ndarray:
        """One random phrasing per event: [N] row ids into ``emb``."""
        out = np.empty(len(events), np.int64)
        for e in np.unique(events):
            rows = np.flatnonzero(events == e)
            ids = self.by_event[(int(e), held_out)]
            out[rows] = ids[rng.integers(len(ids), size=len(rows))]
        return out


def quality(tok: Tokenizer, trip: Triplets, world: np.ndarray, shift: np.ndarray, counts: np.ndarray | None,
            event_names: list[str], slots: np.ndarray | None = None) -> dict:
    """Strict next-event accuracy (the imagined count of the instructed item equals the true
    sub-goal's; split by whether the true count changed), displacement accuracy and tile
    accuracy (on tiles visible in both frames), per event and overall. The imagined inventory is
    ``counts`` drawn into the slots, or the imagined slot tokens ``slots`` [N, 18] as they are
    (a slot the tokenizer cannot read counts as wrong)."""
    if slots is None:
        imagined = tok.draw_inventory(np.concatenate([world, trip.cur[:, WORLD_TILES:]], 1), counts)
    else:
        imagined = np.concatenate([world, slots], 1)
    read = tok.read_inventory(imagined)
    true_read = tok.read_inventory(trip.goal)
    cur_read = tok.read_inventory(trip.cur)
    from .imaginator import shifted_canvas  # the true view overlap

    canvas = shifted_canvas(trip.cur, trip.shift, -1)
    both = canvas >= 0
    both[:, PLAYER] = False  # the player's own tile is always in view
    tile_ok = (world == trip.goal[:, :WORLD_TILES]) & both
    out: dict = {"events": {}}
    event_rows: dict[str, np.ndarray] = {}
    for e in np.unique(trip.event):
        event_rows[event_names[e]] = np.flatnonzero(trip.event == e)
    pooled = {"changed": [], "unchanged": [], "detected": []}
    for name, rows in sorted(event_rows.items()):
        r: dict = {"triplets": int(len(rows)),
                   "shift_accuracy": float((shift[rows] == np.clip(trip.shift[rows], -8, 8)).all(1).mean()),
                   "tile_accuracy": float(tile_ok[rows].sum() / max(both[rows].sum(), 1))}
        item = EVENT_ITEM.get(name)
        if item is not None:
            i = ITEMS.index(item)
            ok = (read[rows, i] == true_read[rows, i]) & (read[rows, i] >= 0)  # unreadable is wrong
            changed = true_read[rows, i] != cur_read[rows, i]
            # Some change imagined, whatever the count: what a change detector would be credited with.
            moved = (read[rows, i] != cur_read[rows, i]) & (read[rows, i] >= 0)
            r["next_event"] = float(ok.mean())
            r["next_event_changed"] = float(ok[changed].mean()) if changed.any() else None
            r["next_event_changed_detected"] = float(moved[changed].mean()) if changed.any() else None
            r["next_event_unchanged"] = float(ok[~changed].mean()) if (~changed).any() else None
            r["changed_share"] = float(changed.mean())
            pooled["changed"].append(ok[changed])
            pooled["unchanged"].append(ok[~changed])
            pooled["detected"].append(moved[changed])
        out["events"][name] = r
    ch, un = np.concatenate(pooled["changed"]), np.concatenate(pooled["unchanged"])
    out["next_event_changed"] = float(ch.mean())
    out["next_event_unchanged"] = float(un.mean())
    out["next_event_changed_detected"] = float(np.concatenate(pooled["detected"]).mean())
    out["next_event"] = float(np.concatenate([ch, un]).mean())
    out["shift_accuracy"] = float((shift == np.clip(trip.shift, -8, 8)).all(1).mean())
    out["tile_accuracy"] = float(tile_ok.sum() / max(both.sum(), 1))
    return out


def copy_quality(tok: Tokenizer, trip: Triplets, event_names: list[str]) -> dict:
    """The copy-the-current-frame baseline on the same metrics."""
    return quality(tok, trip, trip.cur[:, :WORLD_TILES], np.zeros_like(trip.shift), trip.cur_inventory, event_names)


def read_shift(cur: np.ndarray, world: np.ndarray, max_shift: int = 8, min_overlap: int = 9) -> np.ndarray:
    """The displacement an imagined world view shows: the (dx, dy) whose shifted current view
    agrees with ``world`` [N, 63] on the largest share of the tiles both show (the player's own
    tile excluded; at least ``min_overlap`` of them; ties to the smallest |dx| + |dy|).
    For imaginations that have no displacement head (`latent-diffusion`)."""
    from .imaginator import shifted_canvas

    n = len(cur)
    cands = [(dx, dy) for dy in range(-max_shift, max_shift + 1) for dx in range(-max_shift, max_shift + 1)]
    cands.sort(key=lambda d: abs(d[0]) + abs(d[1]))
    best = np.full(n, -1.0)
    out = np.zeros((n, 2), np.int64)
    for d in cands:
        canvas = shifted_canvas(cur, np.broadcast_to(np.array(d), (n, 2)), -1)
        known = canvas >= 0
        known[:, PLAYER] = False
        overlap = known.sum(1)
        if overlap.max() < min_overlap:
            continue
        share = ((canvas == world) & known).sum(1) / np.maximum(overlap, 1)
        better = (share > best) & (overlap >= min_overlap)
        best = np.where(better, share, best)
        out[better] = d
    return out


def latent_quality(tok: Tokenizer, trip: Triplets, imagined_unlit: np.ndarray, event_names: list[str]) -> dict:
    """`quality` of imagined unlit frames [N, 64, 64, 3]: the tokenizer reads them (nearest code
    per tile) for the world tiles and the inventory; the displacement is ``read_shift``'s."""
    tokens = tok.encode(imagined_unlit, [(1.0, False)] * len(imagined_unlit)).astype(np.int64)
    world = tokens[:, :WORLD_TILES]
    return quality(tok, trip, world, read_shift(trip.cur, world), None, event_names, tokens[:, WORLD_TILES:])
