"""Reads a coi play dataset: episodes, events, Goal Drift triplets and hindsight batches.

The layout is the one `coi-dataset` documents (`dataset/src/layout.rs`):
``index/episodes.json``, ``index/events.npz``, ``index/triplets.npz``, ``index/drift.json``
and the recorded episodes under ``blocks/``. Frames of a split are decompressed once into an
uncompressed cache (``cache/<split>-frames.u8``, memory-mapped afterwards), so a batch is a
gather from the page cache rather than a zlib inflate.
"""

from __future__ import annotations

import glob
import json
import os
import sys
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .semantic import lava_moves, pack, unpack

VARIANTS = {"goal_drift": 1, "backward_only": 2, "forward_only": 4, "backward_once_fixed": 8}
SPLITS = ("train", "validation", "test")
FRAME_SHAPE = (64, 64, 3)
_PHRASINGS = Path(__file__).resolve().parents[2] / "instructions" / "phrasings.toml"


def cache_root() -> Path:
    """Datasets and checkpoints between sessions, outside the work tree: ``$COI_CACHE``, else
    ``$XDG_CACHE_HOME/coi``, else ``~/.cache/coi`` (as Rust's ``coi_dataset::cache_root``)."""
    if os.environ.get("COI_CACHE"):
        return Path(os.environ["COI_CACHE"])
    if os.environ.get("XDG_CACHE_HOME"):
        return Path(os.environ["XDG_CACHE_HOME"]) / "coi"
    return Path.home() / ".cache" / "coi"


def default_play_root() -> str:
    return str(cache_root() / "play")


def display_path(path: str | os.PathLike) -> str:
    """A path as a model card may show it: under the cache as ``$COI_CACHE/…``, never this
    machine's absolute path."""
    text, root = str(Path(path).resolve()), str(cache_root().resolve())
    if text == root or text.startswith(root + os.sep):
        return "$COI_CACHE" + text[len(root):]
    for base in (Path(__file__).resolve().parents[2], Path.cwd()):  # the repository, then here
        try:
            return str(Path(path).resolve().relative_to(base))
        except ValueError:
            pass
    return Path(path).name


def default_run(name: str) -> str:
    """Checkpoint and log folder of a training run."""
    return str(cache_root() / "train" / name)


class DatasetError(Exception):
    """A dataset file is missing or damaged; the message names the file."""


@dataclass(frozen=True)
class Episode:
    """One indexed episode (a row of ``index/episodes.json``)."""

    index: int
    path: str
    seed: int
    split: str
    steps: int
    rules: dict
    died: bool


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise DatasetError(f"{path}: corrupt or unreadable: {e}") from e


def load_episode_arrays(folder: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The arrays ``names`` of one recorded episode, all chunks concatenated, checked."""
    meta_path = folder / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise DatasetError(f"{meta_path}: {e}") from e
    chunks = sorted(glob.glob(str(folder / "chunk-*.npz")))
    if len(chunks) < meta.get("chunks", 0):
        raise DatasetError(f"{folder}: {len(chunks)} chunk files, meta.json counts {meta['chunks']}")
    parts: dict[str, list[np.ndarray]] = {n: [] for n in names}
    next_step = 0
    for chunk in chunks:
        arrays = _load_npz(Path(chunk))
        step = arrays.get("step")
        if step is None or len(step) == 0 or int(step[0]) != next_step:
            raise DatasetError(f"{chunk}: corrupt chunk: does not start at step {next_step}")
        for n in names:
            a = arrays.get(n)
            if a is None or len(a) != len(step):
                raise DatasetError(f"{chunk}: corrupt chunk: array {n} missing or of wrong length")
            parts[n].append(a)
        next_step += len(step)
    if next_step == 0:
        raise DatasetError(f"{folder}: the episode has no chunk")
    return {n: np.concatenate(p) for n, p in parts.items()}


def phrasings(path: Path = _PHRASINGS) -> dict[str, dict[str, list[str]]]:
    """Event name -> {"train": [...], "held_out": [...]} from instructions/phrasings.toml."""
    with open(path, "rb") as f:
        return tomllib.load(f)


class FrameCache:
    """Frames and actions of one split's episodes, decompressed once into a memory map."""

    def __init__(self, data: "PlayData", split: str):
        self.split = split
        cache = data.root / "cache"
        cache.mkdir(exist_ok=True)
        episodes = data.episodes(split)
        key = [(e.path, e.steps) for e in episodes]
        frames_path = cache / f"{split}-frames.u8"
        manifest_path = cache / f"{split}-manifest.json"
        manifest = None
        extras = [cache / f"{split}-{name}.npy" for name in ("actions", "perturbed", "lava")]
        if manifest_path.exists() and frames_path.exists() and all(p.exists() for p in extras):
            manifest = json.loads(manifest_path.read_text())
            if manifest.get("key") != [list(k) for k in key]:
                manifest = None
        if manifest is None:
            manifest = self._build(data, split, episodes, key)
        total = manifest["frames"]
        self.frames = np.memmap(frames_path, dtype=np.uint8, mode="r", shape=(total, *FRAME_SHAPE))
        self.actions = np.load(cache / f"{split}-actions.npy", mmap_mode="r")
        # 1 where the recorded action was a perturbation: a state to learn from, not a label.
        self.perturbed = np.load(cache / f"{split}-perturbed.npy", mmap_mode="r")
        # Which actions would step onto lava (bits, ``semantic.pack``), from the recorded
        # semantic map: privileged, for a training loss, never a policy input.
        self.lava = np.load(cache / f"{split}-lava.npy", mmap_mode="r")
        # Row of each episode's first frame; -1 where the episode could not be read.
        self.offset = np.full(len(data.episode_list), -1, dtype=np.int64)
        for k, v in manifest["offset"].items():
            self.offset[int(k)] = v
        self.skipped = manifest["skipped"]

    @staticmethod
    def _build(data, split, episodes, key):
        cache = data.root / "cache"
        frames_path = cache / f"{split}-frames.u8"
        manifest_path = cache / f"{split}-manifest.json"
        total = sum(e.steps for e in episodes)
        tmp = frames_path.with_suffix(".tmp")
        out = np.memmap(tmp, dtype=np.uint8, mode="w+", shape=(max(total, 1), *FRAME_SHAPE))
        actions = np.full(max(total, 1), -1, dtype=np.int16)
        perturbed = np.zeros(max(total, 1), dtype=np.uint8)
        lava = np.zeros(max(total, 1), dtype=np.uint32)
        offset, skipped, at = {}, [], 0
        for e in episodes:
            try:
                arrays = load_episode_arrays(data.root / e.path, ("frame", "action", "perturbed", "semantic"))
            except DatasetError as err:
                print(f"coi_training: skipping episode {e.path}: {err}", file=sys.stderr)
                skipped.append({"path": e.path, "reason": str(err)})
                continue
            if len(arrays["frame"]) != e.steps:
                reason = f"{e.path}: {len(arrays['frame'])} frames on disk, the index says {e.steps}"
                print(f"coi_training: skipping episode {e.path}: {reason}", file=sys.stderr)
                skipped.append({"path": e.path, "reason": reason})
                continue
            out[at : at + e.steps] = arrays["frame"]
            actions[at : at + e.steps] = arrays["action"]
            perturbed[at : at + e.steps] = arrays["perturbed"]
            lava[at : at + e.steps] = pack(lava_moves(arrays["semantic"]))
            offset[e.index] = at
            at += e.steps
        out.flush()
        del out
        os.replace(tmp, frames_path)
        np.save(cache / f"{split}-actions.npy", actions)
        np.save(cache / f"{split}-perturbed.npy", perturbed)
        np.save(cache / f"{split}-lava.npy", lava)
        manifest = {"key": [list(k) for k in key], "frames": max(total, 1), "offset": offset, "skipped": skipped}
        manifest_path.write_text(json.dumps(manifest))
        return json.loads(manifest_path.read_text())

    def has(self, episode: np.ndarray) -> np.ndarray:
        """Which of these episodes are in the cache."""
        return self.offset[episode] >= 0

    def rows(self, episode: np.ndarray, step: np.ndarray) -> np.ndarray:
        """Row indices of (episode, step) pairs; every episode must be in the cache."""
        return self.offset[episode] + step.astype(np.int64)


class PlayData:
    """An indexed dataset (after ``coi drift``)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        index = self.root / "index"
        try:
            rows = json.loads((index / "episodes.json").read_text())
            self.report = json.loads((index / "drift.json").read_text())
        except (OSError, ValueError) as e:
            raise DatasetError(f"{index}: {e}; run `coi drift` first") from e
        self.episode_list = [
            Episode(i, r["path"], r["seed"], r["split"], r["steps"], r["rules"], r["died"])
            for i, r in enumerate(rows)
        ]
        self.event_names: list[str] = self.report["event_names"]
        self.events = _load_npz(index / "events.npz")
        self.all_triplets = _load_npz(index / "triplets.npz")
        steps = np.array([e.steps for e in self.episode_list], dtype=np.int64)
        t = self.all_triplets
        if len(t["episode"]) and (t["episode"].max() >= len(steps) or (t["goal"] >= steps[t["episode"]]).any()):
            raise DatasetError(f"{index / 'triplets.npz'}: triplets point outside the indexed episodes")
        self._split = np.array([SPLITS.index(e.split) for e in self.episode_list], dtype=np.int8)
        self._phrasings = phrasings()
        self._caches: dict[str, FrameCache] = {}

    def episodes(self, split: str) -> list[Episode]:
        return [e for e in self.episode_list if e.split == split]

    def triplets(self, variant: str, split: str) -> dict[str, np.ndarray]:
        """Columns episode, obs, goal, event, k, drift of ``variant`` in ``split``."""
        t = self.all_triplets
        keep = (t["variants"] & VARIANTS[variant]) != 0
        keep &= self._split[t["episode"]] == SPLITS.index(split)
        return {k: v[keep] for k, v in t.items()}

    def instructions(self, event: int, held_out: bool = False) -> list[str]:
        """Phrasings of event kind ``event``: train ones, or the held-out ones (never train on them)."""
        entry = self._phrasings.get(self.event_names[event], {})
        return list(entry.get("held_out" if held_out else "train", []))

    def hindsight(self, split: str, gap_min: int = 2, gap_max: int = 40, delta_min: int = 1,
                  drop_goal: float = 0.1, seed: int = 0, epoch: int = 0) -> dict[str, np.ndarray]:
        """STEVE-1 packed hindsight pairs of one epoch: columns episode, step, goal (-1: dropped)."""
        eps, steps_out, goals_out = [], [], []
        for e in self.episodes(split):
            rng = np.random.default_rng([seed, epoch, e.seed])
            gaps = rng.integers(max(gap_min, 1), max(gap_max, gap_min, 1) + 1, size=e.steps // max(gap_min, 1) + 2)
            points = np.cumsum(gaps)
            # Goal steps at cumulative gaps; the one that would pass the end is the last frame.
            points = np.append(points[points < e.steps - 1], e.steps - 1)
            step = np.arange(e.steps)
            at = np.searchsorted(points, step + delta_min, side="left")
            ok = at < len(points)
            step, goal = step[ok], points[at[ok]]
            goal = np.where(rng.random(len(goal)) < drop_goal, -1, goal)
            eps.append(np.full(len(step), e.index, dtype=np.int64))
            steps_out.append(step)
            goals_out.append(goal)
        if not eps:
            return {"episode": np.zeros(0, np.int64), "step": np.zeros(0, np.int64), "goal": np.zeros(0, np.int64)}
        return {"episode": np.concatenate(eps), "step": np.concatenate(steps_out), "goal": np.concatenate(goals_out)}

    def frames(self, split: str) -> FrameCache:
        if split not in self._caches:
            self._caches[split] = FrameCache(self, split)
        return self._caches[split]

    def hindsight_batch(self, split: str, pairs: dict[str, np.ndarray], rows: np.ndarray, history: int = 0):
        """(obs uint8 [B,64,64,3·(1+history)], goal uint8 [B,64,64,3], action int16 [B], has_goal
        bool [B], expert bool [B]: the action is the expert's, not a perturbation or the missing
        last one). With ``history`` the frames 1…history steps earlier follow the current one
        channel-wise (the episode's first frame stands in before its start)."""
        cache = self.frames(split)
        ep, step, goal = pairs["episode"][rows], pairs["step"][rows], pairs["goal"][rows]
        keep = cache.has(ep)
        ep, step, goal = ep[keep], step[keep], goal[keep]
        obs_rows = cache.rows(ep, step)
        has_goal = goal >= 0
        goal_rows = cache.rows(ep, np.where(has_goal, goal, step))
        goal_frames = cache.frames[goal_rows]
        goal_frames[~has_goal] = 0
        action = np.asarray(cache.actions[obs_rows])
        expert = (np.asarray(cache.perturbed[obs_rows]) == 0) & (action >= 0)
        obs = cache.frames[obs_rows]
        if history:
            earlier = [cache.frames[cache.rows(ep, np.maximum(step - j, 0))] for j in range(1, history + 1)]
            obs = np.concatenate([obs, *earlier], axis=-1)
        return obs, goal_frames, action, has_goal, expert

    def next_frames(self, split: str, pairs: dict[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
        """For the rows ``hindsight_batch`` returns (the same filter): the frame one step later,
        the result of the row's action (a goal is always later, so that step is recorded)."""
        cache = self.frames(split)
        ep, step = pairs["episode"][rows], pairs["step"][rows]
        keep = cache.has(ep)
        ep, step = ep[keep], step[keep]
        last = np.array([self.episode_list[e].steps - 1 for e in ep], dtype=np.int64)
        return cache.frames[cache.rows(ep, np.minimum(step + 1, last))]

    def lava_batch(self, split: str, pairs: dict[str, np.ndarray], rows: np.ndarray) -> np.ndarray:
        """For the rows ``hindsight_batch`` returns (the same filter): which actions step onto
        lava there, bool [B, actions]."""
        cache = self.frames(split)
        ep, step = pairs["episode"][rows], pairs["step"][rows]
        keep = cache.has(ep)
        return unpack(cache.lava[cache.rows(ep[keep], step[keep])])

    def triplet_batch(self, split: str, triplets: dict[str, np.ndarray], rows: np.ndarray, rng: np.random.Generator):
        """(obs, sub-goal, instruction texts, k) for the given triplet rows; a random train phrasing each."""
        cache = self.frames(split)
        ep = triplets["episode"][rows]
        rows = rows[cache.has(ep)]
        ep = triplets["episode"][rows]
        obs = cache.frames[cache.rows(ep, triplets["obs"][rows])]
        goal = cache.frames[cache.rows(ep, triplets["goal"][rows])]
        texts = []
        for kind in triplets["event"][rows]:
            choices = self.instructions(int(kind))
            texts.append(choices[rng.integers(len(choices))])
        return obs, goal, texts, triplets["k"][rows]
