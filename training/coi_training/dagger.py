"""DAgger data: the labelled rollouts of ``coi dagger`` (one folder per round).

Every recorded state carries the scripted expert's action under the instruction in force
(``expert_action``, a privileged label the policy never saw) and the step its goal was made
from (``goal_step``); oracle rollouts also record the oracle's look-ahead frames
(``oracle_step``/``oracle_frame``), so a state is paired with the very goal frame the policy
acted on. Rollouts without a goal record the look-aheads too, so each of their states pairs
with the goal the oracle would have shown there (DAgger for the goal-conditioned policy on the
states a weaker policy reaches).
"""

from __future__ import annotations

import glob
import sys
from pathlib import Path

import numpy as np

from .data import DatasetError, _load_npz
from .semantic import LAVA, lava_moves

LAVA_RADIUS = 2  # "near lava": a move or two from stepping in


def episode_folders(root: str | Path) -> list[Path]:
    """Episode folders of one round (``<cell>/episodes/<episode>/meta.json``), sorted."""
    return sorted(Path(p).parent for p in glob.glob(str(Path(root) / "*" / "episodes" / "*" / "meta.json")))


def _episode(folder: Path) -> dict[str, np.ndarray]:
    chunks = sorted(glob.glob(str(folder / "chunk-*.npz")))
    if not chunks:
        raise DatasetError(f"{folder}: the episode has no chunk")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("frame", "expert_action", "goal_step", "oracle_step",
                                                           "oracle_frame", "near_lava", "lava_moves")}
    for chunk in chunks:
        arrays = _load_npz(Path(chunk))
        if "expert_action" not in arrays:
            raise DatasetError(f"{chunk}: no expert_action column: not a `coi dagger` recording")
        arrays["near_lava"] = near_lava(arrays["semantic"])
        arrays["lava_moves"] = lava_moves(arrays["semantic"])
        for k in parts:
            parts[k].append(arrays[k])
    return {k: np.concatenate(v) for k, v in parts.items()}


def near_lava(semantic: np.ndarray, radius: int = LAVA_RADIUS) -> np.ndarray:
    """Per state: lava within ``radius`` tiles (Chebyshev) of the player, from the recorded
    semantic window (``[step, x, y]``, the player at the centre)."""
    c = semantic.shape[1] // 2
    return (semantic[:, c - radius : c + radius + 1, c - radius : c + radius + 1] == LAVA).any(axis=(1, 2))


class DaggerData:
    """All labelled states of the given rounds, in memory: frames, goal frames, labels."""

    def __init__(self, roots: list[str | Path]):
        frames, state, prev, goal_index, labels, oracle, lava, moves = [], [], [], [], [], [], [], []
        self.episodes, self.skipped, n_oracle, n_frames = 0, [], 0, 0
        for root in roots:
            folders = episode_folders(root)
            if not folders:
                raise DatasetError(f"{root}: no `coi dagger` episodes")
            for folder in folders:
                try:
                    e = _episode(folder)
                except DatasetError as err:
                    print(f"coi_training: skipping {folder}: {err}", file=sys.stderr)
                    self.skipped.append(str(folder))
                    continue
                keep = e["expert_action"] >= 0
                # The goal: the newest oracle frame made at or before the source step of the
                # goal the policy acted on, or, where it acted without one, before this step.
                source = np.where(e["goal_step"] >= 0, e["goal_step"], np.arange(len(e["goal_step"])))
                at = np.searchsorted(e["oracle_step"], source, side="right") - 1
                has_goal = at >= 0
                steps = np.arange(len(keep))
                frames.append(e["frame"])
                state.append((n_frames + steps)[keep])
                # The frame one step earlier, for a policy with history (the first stands in).
                prev.append((n_frames + np.maximum(steps - 1, 0))[keep])
                goal_index.append(np.where(has_goal, at + n_oracle, -1)[keep])
                labels.append(e["expert_action"][keep].astype(np.int16))
                lava.append(e["near_lava"][keep])
                moves.append(e["lava_moves"][keep])
                oracle.append(e["oracle_frame"])
                n_oracle += len(e["oracle_frame"])
                n_frames += len(keep)
                self.episodes += 1
        self.frames = np.concatenate(frames)
        self.state = np.concatenate(state)
        self.prev = np.concatenate(prev)
        self.goal_index = np.concatenate(goal_index)
        self.labels = np.concatenate(labels)
        self.near_lava = np.concatenate(lava)
        self.lava_moves = np.concatenate(moves)  # [states, actions]: which actions step onto lava
        self.oracle = np.concatenate(oracle) if n_oracle else np.zeros((1, 64, 64, 3), np.uint8)

    def __len__(self) -> int:
        return len(self.labels)

    def sampling_weights(self, lava_weight: float) -> np.ndarray | None:
        """Draw probabilities with states near lava ``lava_weight`` times as likely (None: uniform)."""
        if lava_weight == 1.0:
            return None
        w = np.where(self.near_lava, lava_weight, 1.0)
        return w / w.sum()

    def batch(self, rows: np.ndarray, rng: np.random.Generator, drop_goal: float, history: int = 0):
        """(obs, goal frame, expert action, has goal, is label) as ``PlayData.hindsight_batch``;
        a goal is dropped with probability ``drop_goal`` (unconditional training on these states)."""
        if history > 1:
            raise ValueError("DAgger states keep one earlier frame")
        gi = self.goal_index[rows]
        has_goal = (gi >= 0) & (rng.random(len(rows)) >= drop_goal)
        goal = self.oracle[np.where(has_goal, gi, 0)]
        goal[~has_goal] = 0
        obs = self.frames[self.state[rows]]
        if history:
            obs = np.concatenate([obs, self.frames[self.prev[rows]]], axis=-1)
        return obs, goal, self.labels[rows], has_goal, np.ones(len(rows), dtype=bool)
