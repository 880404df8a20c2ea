"""Crafter frames as tile tokens: one token per 7-px tile, lighting factored out.

A 64×64 Crafter frame is an exact render of a 9×9 grid of 7-px tiles (``frame[:63, :63]``): rows
0–6 are the 9×7 world view (player at column 4, row 3), rows 7–8 the 18 inventory slots (slot i
shows item i of Crafter's inventory order, icon + digit, nothing when the count is 0). Row and
column 63 are black.

Crafter lights the world view (``crafter/engine.py``, ``LocalView._light`` and ``_sleep``): a lit
tile is a per-pixel function of the unlit tile, the frame's daylight ``d`` and whether the player
sleeps, plus (only for ``d < 0.5``) noise from the world's generator under a vignette. Tokens name
unlit tiles; the frame's lighting *mode* (d, sleeping) is estimated from the player's tile, which
sits at the vignette's centre where the noise vanishes, and re-applied on decode.

The tokenizer is a nearest-neighbour codebook grown over unlit play frames (daylight 1, awake):
a tile farther than ``threshold`` from every code becomes a new code; codes never change once
added. The Rust twin is ``models/src/tiles.rs``; ``tiles.safetensors`` holds everything both need.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TILE = 7
GRID = 9
WORLD_ROWS = 7
WORLD_TILES = GRID * WORLD_ROWS  # 63
TILES = GRID * GRID  # 81
PLAYER = 3 * GRID + 4  # the player's tile
SLOTS = TILES - WORLD_TILES  # 18 inventory slots
ITEMS = ("health", "food", "drink", "energy", "sapling", "wood", "stone", "coal", "iron", "diamond",
         "wood_pickaxe", "stone_pickaxe", "iron_pickaxe", "wood_sword", "stone_sword", "iron_sword")
MAX_COUNT = 9
# Crafter's daylight over a day (env.py `_update_time`), at every step of its 300-step cycle.
CYCLE = 300


def daylight_levels() -> np.ndarray:
    """Every daylight value Crafter renders, ascending (float32); 1.0 is constant daylight."""
    progress = (np.arange(CYCLE) / CYCLE) % 1 + 0.3
    d = 1 - np.abs(np.cos(np.pi * progress)) ** 3
    return np.unique(np.append(d, 1.0)).astype(np.float32)


def to_tiles(frames: np.ndarray) -> np.ndarray:
    """[N, 64, 64, 3] uint8 → [N, 81, 7, 7, 3], tiles in row-major grid order."""
    n = frames.shape[0]
    t = frames[:, : GRID * TILE, : GRID * TILE].reshape(n, GRID, TILE, GRID, TILE, 3)
    return t.transpose(0, 1, 3, 2, 4, 5).reshape(n, TILES, TILE, TILE, 3)


def from_tiles(tiles: np.ndarray) -> np.ndarray:
    """[N, 81, 7, 7, 3] → [N, 64, 64, 3] uint8 with Crafter's black last row and column."""
    n = tiles.shape[0]
    out = np.zeros((n, 64, 64, 3), np.uint8)
    t = tiles.reshape(n, GRID, GRID, TILE, TILE, 3).transpose(0, 1, 3, 2, 4, 5)
    out[:, : GRID * TILE, : GRID * TILE] = t.reshape(n, GRID * TILE, GRID * TILE, 3)
    return out


def _desaturate(img: np.ndarray, factor: float) -> np.ndarray:
    """PIL ``ImageEnhance.Color(img).enhance(factor)`` for 0 ≤ factor ≤ 1 on uint8 RGB: a blend
    with the image's ``L`` conversion, in float32, truncated as Pillow's C code does."""
    x = img.astype(np.int32)
    gray = (x[..., 0] * 19595 + x[..., 1] * 38470 + x[..., 2] * 7471 + 0x8000) >> 16
    gray = gray[..., None].astype(np.float32)
    return (gray + np.float32(factor) * (x.astype(np.float32) - gray)).astype(np.uint8)


def light(unlit: np.ndarray, daylight: float, sleeping: bool) -> np.ndarray:
    """Crafter's lighting of world tiles (uint8 [..., 3]) without the night noise."""
    night = _desaturate(unlit, 0.4).astype(np.float64)
    night = 0.5 * night + 0.5 * np.array([0.0, 16.0, 64.0])
    lit = float(daylight) * unlit.astype(np.float64) + (1 - float(daylight)) * night
    if sleeping:
        lit = _desaturate(lit.astype(np.uint8), 0.0).astype(np.float64)
        lit = 0.5 * lit + 0.5 * np.array([0.0, 0.0, 16.0])
    return lit.astype(np.uint8)


@dataclass
class Tokenizer:
    """The codebook and what the inventory slots mean.

    codes: [C, 7, 7, 3] uint8 unlit tiles; player: code ids seen on the player's tile;
    slot_count: [18, C] int8, the count a code shows in a slot (-1: never seen there);
    slot_code: [18, 10] int32, the code drawn for each count (-1: never seen)."""

    codes: np.ndarray
    player: np.ndarray
    slot_count: np.ndarray
    slot_code: np.ndarray
    threshold: float

    @property
    def size(self) -> int:
        return len(self.codes)

    # -- lighting modes -------------------------------------------------------------------
    @staticmethod
    def modes() -> list[tuple[float, bool]]:
        return [(float(d), s) for s in (False, True) for d in daylight_levels()]

    def _lit_codes(self, mode: tuple[float, bool]) -> np.ndarray:
        cache = self.__dict__.setdefault("_lit", {})
        if mode not in cache:
            cache[mode] = light(self.codes, *mode).reshape(self.size, -1).astype(np.float64)
        return cache[mode]

    def estimate_mode(self, frame_tiles: np.ndarray) -> tuple[float, bool]:
        """The lighting mode whose lit player codes are nearest the frame's player tile."""
        tile = frame_tiles[PLAYER].reshape(-1).astype(np.float64)
        best, best_mode = np.inf, (1.0, False)
        for mode in self.modes():
            lit = self._lit_codes(mode)[self.player]
            dist = ((lit - tile) ** 2).sum(1).min()
            if dist < best:
                best, best_mode = dist, mode
        return best_mode

    # -- encode / decode ------------------------------------------------------------------
    @staticmethod
    def _nearest(tiles: np.ndarray, codes: np.ndarray) -> np.ndarray:
        # float64 holds these integer distances exactly, so the first nearest code is the one
        # the Rust twin's integer distances pick.
        x = tiles.reshape(len(tiles), -1).astype(np.float64)
        c = codes.astype(np.float64)
        d = (x * x).sum(1, keepdims=True) - 2 * x @ c.T + (c * c).sum(1)[None]
        return d.argmin(1).astype(np.int32)

    def encode(self, frames: np.ndarray, modes: list[tuple[float, bool]]) -> np.ndarray:
        """[N, 64, 64, 3] frames lit by ``modes`` → [N, 81] int32 tokens (world tiles matched
        against the lit codes, inventory slots against the unlit ones)."""
        tiles = to_tiles(frames)
        out = np.empty((len(frames), TILES), np.int32)
        unlit = self.codes.reshape(self.size, -1).astype(np.float64)
        out[:, WORLD_TILES:] = self._nearest(tiles[:, WORLD_TILES:].reshape(-1, TILE, TILE, 3),
                                             unlit).reshape(len(frames), SLOTS)
        by_mode: dict[tuple[float, bool], list[int]] = {}
        for i, m in enumerate(modes):
            by_mode.setdefault(m, []).append(i)
        for m, rows in by_mode.items():
            w = tiles[rows, :WORLD_TILES].reshape(-1, TILE, TILE, 3)
            out[rows, :WORLD_TILES] = self._nearest(w, self._lit_codes(m)).reshape(len(rows), WORLD_TILES)
        return out

    def encode_frame(self, frame: np.ndarray) -> tuple[np.ndarray, tuple[float, bool]]:
        """One frame → (tokens [81], its estimated lighting mode): what a runtime sees."""
        mode = self.estimate_mode(to_tiles(frame[None])[0])
        return self.encode(frame[None], [mode])[0], mode

    def decode(self, tokens: np.ndarray, mode: tuple[float, bool] = (1.0, False)) -> np.ndarray:
        """[N, 81] tokens → [N, 64, 64, 3] frames, the world view lit by ``mode``."""
        tiles = self.codes[tokens].copy()
        if mode != (1.0, False):
            tiles[:, :WORLD_TILES] = light(tiles[:, :WORLD_TILES], *mode)
        return from_tiles(tiles)

    # -- inventory ------------------------------------------------------------------------
    def read_inventory(self, tokens: np.ndarray) -> np.ndarray:
        """[N, 81] tokens → [N, 16] counts (−1 where a slot shows a code never seen there)."""
        slots = tokens[:, WORLD_TILES : WORLD_TILES + len(ITEMS)]
        return self.slot_count[np.arange(len(ITEMS))[None], slots].astype(np.int32)

    def draw_inventory(self, tokens: np.ndarray, counts: np.ndarray) -> np.ndarray:
        """Tokens with the inventory slots redrawn for ``counts`` [N, 16]; a (slot, count) never
        seen keeps the slot's current code."""
        out = tokens.copy()
        for i in range(len(ITEMS)):
            code = self.slot_code[i, np.clip(counts[:, i], 0, MAX_COUNT)]
            cur = out[:, WORLD_TILES + i]
            out[:, WORLD_TILES + i] = np.where(code >= 0, code, cur)
        return out

    # -- files ----------------------------------------------------------------------------
    def tensors(self) -> dict[str, np.ndarray]:
        player = np.zeros(self.size, np.uint8)
        player[self.player] = 1
        # int64 tables: candle reads i64, not i8.
        return {"codes": self.codes, "player": player, "levels": daylight_levels(), "slot_count": self.slot_count.astype(np.int64),
                "slot_code": self.slot_code.astype(np.int64)}

    def save(self, path: Path, report: dict) -> None:
        from safetensors.numpy import save_file

        save_file({k: np.ascontiguousarray(v) for k, v in self.tensors().items()}, str(path),
                  metadata={"threshold": str(self.threshold)})
        path.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")

    @classmethod
    def load(cls, path: Path) -> "Tokenizer":
        from safetensors import safe_open

        with safe_open(str(path), "numpy") as f:
            t = {k: f.get_tensor(k) for k in f.keys()}
            threshold = float(f.metadata()["threshold"])
        return cls(t["codes"], np.flatnonzero(t["player"]).astype(np.int32), t["slot_count"].astype(np.int8),
                   t["slot_code"].astype(np.int32), threshold)


def grow(frames_iter, threshold: float) -> tuple[np.ndarray, set[int]]:
    """Grows a codebook over unlit frames: (codes [C, 7, 7, 3], ids seen on the player tile).
    A tile whose mean squared distance (0–255 scale) to every code exceeds ``threshold``
    becomes a code, in order of first appearance."""
    codes = np.zeros((0, TILE, TILE, 3), np.uint8)
    player: set[int] = set()
    for frames in frames_iter:
        tiles = to_tiles(frames)
        flat = np.ascontiguousarray(tiles.reshape(-1, TILE * TILE * 3))
        _, first = np.unique(flat.view(np.dtype((np.void, flat.shape[1]))), return_index=True)
        for row in flat[np.sort(first)]:
            x = row.astype(np.float32)
            if len(codes):
                c = codes.reshape(len(codes), -1).astype(np.float32)
                if ((c - x) ** 2).mean(1).min() <= threshold:
                    continue
            codes = np.concatenate([codes, row.reshape(1, TILE, TILE, 3)])
        c = codes.reshape(len(codes), -1).astype(np.float32)
        centre = tiles[:, PLAYER].reshape(len(tiles), -1).astype(np.float32)
        player.update(Tokenizer._nearest(centre, c).tolist())
    return codes, player


def inventory_tables(tokens: np.ndarray, inventory: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Which count each code shows in each slot, by majority over play frames."""
    votes = np.zeros((len(ITEMS), size, MAX_COUNT + 1), np.int64)
    for i in range(len(ITEMS)):
        np.add.at(votes[i], (tokens[:, WORLD_TILES + i], np.clip(inventory[:, i], 0, MAX_COUNT)), 1)
    slot_count = np.where(votes.sum(2) > 0, votes.argmax(2), -1).astype(np.int8)
    slot_count = np.concatenate([slot_count, np.full((SLOTS - len(ITEMS), size), -1, np.int8)])
    slot_code = np.where(votes.sum(1) > 0, votes.argmax(1), -1).astype(np.int32)
    slot_code = np.concatenate([slot_code, np.full((SLOTS - len(ITEMS), MAX_COUNT + 1), -1, np.int32)])
    return slot_count, slot_code
