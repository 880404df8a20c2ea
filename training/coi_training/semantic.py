"""Crafter's semantic map as the recorder stores it, and what it says about the player's moves.

Every recorded step carries ``semantic``: the 64×64 window of Crafter's SemanticView around the
player (``[x][y]``, the player at ``CENTRE``), ids as ``coi_protocol::payload::semantic``. It is
privileged: training may read it (labels, losses), a policy never sees it.
"""

from __future__ import annotations

import numpy as np
from crafter import constants

# Crafter's SemanticView ids: materials in the world's order, then objects.
MATERIALS = {0: "none", 1: "water", 2: "grass", 3: "stone", 4: "path", 5: "sand", 6: "tree", 7: "lava",
             8: "coal", 9: "iron", 10: "diamond", 11: "table", 12: "furnace"}
LAVA = 7
CENTRE = 32
NUM_ACTIONS = len(constants.actions)
DO = constants.actions.index("do")
# A move turns the player and steps onto the tile ahead if it is free; lava is free to the
# player (crafter/objects.py, Player._move) and kills it there.
MOVES = {constants.actions.index(f"move_{name}"): delta
         for name, delta in (("left", (-1, 0)), ("right", (1, 0)), ("up", (0, -1)), ("down", (0, 1)))}


def lava_moves(semantic: np.ndarray) -> np.ndarray:
    """Per step (``semantic`` [n, 64, 64]): which actions step onto lava, as a bool [n, NUM_ACTIONS]."""
    out = np.zeros((len(semantic), NUM_ACTIONS), dtype=bool)
    for action, (dx, dy) in MOVES.items():
        out[:, action] = semantic[:, CENTRE + dx, CENTRE + dy] == LAVA
    return out


def pack(mask: np.ndarray) -> np.ndarray:
    """A [n, NUM_ACTIONS] bool mask as one uint32 per step (bit a: action a)."""
    return (mask.astype(np.uint32) << np.arange(NUM_ACTIONS, dtype=np.uint32)).sum(axis=1).astype(np.uint32)


def unpack(bits: np.ndarray) -> np.ndarray:
    """Inverse of ``pack``."""
    return ((np.asarray(bits, dtype=np.uint32)[:, None] >> np.arange(NUM_ACTIONS, dtype=np.uint32)) & 1).astype(bool)
