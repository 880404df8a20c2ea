"""The `coi` Imaginator: absorbing-state discrete diffusion over Crafter's tile tokens.

InstructPix2Pix's structure carried into token space (`training/coi_training/tiles.py` makes the
tokens). Two transformers, named as the Rust model (`models/src/imaginator.rs`) names them:

- ``motion``: reads the instruction (all-MiniLM-L6-v2's sentence embedding as ``text_tokens``
  learned tokens, or with ``text_conditioning = "goal_queries"`` as many learned queries that read
  its token states), the horizon k (how many steps ahead to imagine: one ``horizon`` token),
  whether the instruction is being followed (one ``instructed`` token: Goal Drift triplets are
  cut around events, and most events of play data came about while the expert followed another
  instruction; the runtime always imagines as instructed) and the current frame's 81 tokens, and from two query tokens predicts
  *where the view goes* (``shift``: the player's displacement, one class per (dx, dy) with
  |dx|, |dy| ≤ ``max_shift``) and the sub-goal's inventory (``inventory``: a count 0–9 per item).
- ``painter``: the current world view shifted by that displacement is the starting canvas
  (revealed tiles are ``UNKNOWN``); given the canvas, the instruction and the partly unmasked
  sub-goal, it predicts every masked world tile. Decoding starts fully masked and unmasks the
  most confident tiles over ``steps`` rounds (MaskGIT's cosine schedule), so it fills the
  revealed strip and the tiles acted on rather than drawing the whole grid.

Classifier-free guidance on text and on image (IP2P's dual guidance); training drops the text,
the image, or both, 5% each, to a learned null. The inventory rows of the imagined frame are
drawn from the predicted counts with the tokenizer's slot table.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .tiles import GRID, ITEMS, MAX_COUNT, TILES, WORLD_ROWS, WORLD_TILES

QUERIES = 2  # shift, inventory


@dataclass(frozen=True)
class ImaginatorConfig:
    codes: int  # tokenizer codebook size
    dim: int = 128
    heads: int = 4
    motion_layers: int = 2
    painter_layers: int = 3
    mlp: int = 512
    text_dim: int = 384
    text_tokens: int = 4
    max_shift: int = 8
    max_horizon: int = 16  # largest k the horizon embedding knows
    # How the instruction becomes its ``text_tokens`` tokens: "sentence" (the sentence embedding,
    # projected) or "goal_queries" (learned queries that read MiniLM's token states).
    text_conditioning: str = "sentence"

    def to_dict(self) -> dict:
        d = asdict(self)
        if d["text_conditioning"] == "sentence":  # the cards and checkpoints from before the choice
            del d["text_conditioning"]
        return d

    @property
    def shifts(self) -> int:
        return (2 * self.max_shift + 1) ** 2

    # Extra token ids after the codes.
    @property
    def mask_id(self) -> int:  # a sub-goal tile not decided yet
        return self.codes

    @property
    def unknown_id(self) -> int:  # a canvas tile the current frame does not show
        return self.codes

    @property
    def null_id(self) -> int:  # the image condition dropped (guidance)
        return self.codes + 1


class Block(nn.Module):
    """Pre-norm transformer block: ``norm1`` → ``attn.{qkv,out}`` → ``norm2`` → ``mlp.{fc1,fc2}``."""

    def __init__(self, dim: int, heads: int, mlp: int):
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(dim)
        self.attn = nn.ModuleDict({"qkv": nn.Linear(dim, 3 * dim), "out": nn.Linear(dim, dim)})
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = nn.ModuleDict({"fc1": nn.Linear(dim, mlp), "fc2": nn.Linear(mlp, dim)})

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        h = self.norm1(x)
        q, k, v = self.attn["qkv"](h).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        att = (q @ k.transpose(-1, -2)) / math.sqrt(d // self.heads)
        h = (att.softmax(-1) @ v).transpose(1, 2).reshape(b, n, d)
        x = x + self.attn["out"](h)
        return x + self.mlp["fc2"](F.gelu(self.mlp["fc1"](self.norm2(x))))


class Text(nn.Module):
    """Sentence embedding → ``text_tokens`` tokens (``proj``); ``null`` is the dropped text."""

    def __init__(self, cfg: ImaginatorConfig):
        super().__init__()
        self.cfg = cfg
        self.proj = nn.Linear(cfg.text_dim, cfg.text_tokens * cfg.dim)
        self.null = nn.Parameter(torch.zeros(cfg.text_tokens, cfg.dim))

    def forward(self, text: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        t = self.proj(text).view(-1, self.cfg.text_tokens, self.cfg.dim)
        return torch.where(keep[:, None, None], t, self.null[None].expand_as(t))


class GoalQueries(nn.Module):
    """MiniLM's token states [B, L, 384] (zero rows pad) → ``text_tokens`` learned goal queries
    that read them in one cross-attention block: the paper's [GOAL] tokens and Q-Former, scaled
    to this machine. ``null`` is the dropped text."""

    def __init__(self, cfg: ImaginatorConfig):
        super().__init__()
        self.cfg = cfg
        self.proj = nn.Linear(cfg.text_dim, cfg.dim)
        self.queries = nn.Parameter(torch.randn(cfg.text_tokens, cfg.dim) * 0.02)
        self.norm_q = nn.LayerNorm(cfg.dim)
        self.norm_kv = nn.LayerNorm(cfg.dim)
        self.attn = nn.MultiheadAttention(cfg.dim, cfg.heads, batch_first=True)
        self.norm_mlp = nn.LayerNorm(cfg.dim)
        self.mlp = nn.Sequential(nn.Linear(cfg.dim, cfg.mlp), nn.GELU(), nn.Linear(cfg.mlp, cfg.dim))
        self.null = nn.Parameter(torch.zeros(cfg.text_tokens, cfg.dim))

    def forward(self, states: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
        pad = states.abs().sum(-1) == 0
        kv = self.norm_kv(self.proj(states))
        q = self.queries[None].expand(states.shape[0], -1, -1)
        x = q + self.attn(self.norm_q(q), kv, kv, key_padding_mask=pad, need_weights=False)[0]
        x = x + self.mlp(self.norm_mlp(x))
        return torch.where(keep[:, None, None], x, self.null[None].expand_as(x))


def text_module(cfg: ImaginatorConfig) -> nn.Module:
    if cfg.text_conditioning not in ("sentence", "goal_queries"):
        raise ValueError(f"text_conditioning {cfg.text_conditioning!r}: sentence or goal_queries")
    return GoalQueries(cfg) if cfg.text_conditioning == "goal_queries" else Text(cfg)


def conditions(net: nn.Module, text: torch.Tensor, keep_text: torch.Tensor, k: torch.Tensor,
               instructed: torch.Tensor) -> torch.Tensor:
    """The condition tokens of ``motion`` and ``painter``: instruction, horizon, instructed."""
    return torch.cat([net.text(text, keep_text), net.horizon(k)[:, None], net.instructed(instructed.long())[:, None]], 1)


class Motion(nn.Module):
    def __init__(self, cfg: ImaginatorConfig):
        super().__init__()
        self.text = text_module(cfg)
        self.horizon = nn.Embedding(cfg.max_horizon + 1, cfg.dim)
        self.instructed = nn.Embedding(2, cfg.dim)
        self.tokens = nn.Embedding(cfg.codes + 2, cfg.dim)
        self.pos = nn.Parameter(torch.randn(TILES, cfg.dim) * 0.02)
        self.queries = nn.Parameter(torch.randn(QUERIES, cfg.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads, cfg.mlp) for _ in range(cfg.motion_layers))
        self.norm = nn.LayerNorm(cfg.dim)
        self.shift = nn.Linear(cfg.dim, cfg.shifts)
        self.inventory = nn.Linear(cfg.dim, len(ITEMS) * (MAX_COUNT + 1))

    def forward(self, cur: torch.Tensor, text: torch.Tensor, keep_text: torch.Tensor, k: torch.Tensor,
                instructed: torch.Tensor):
        b = cur.shape[0]
        t = conditions(self, text, keep_text, k, instructed)
        x = torch.cat([t, self.queries[None].expand(b, -1, -1), self.tokens(cur) + self.pos[None]], 1)
        for blk in self.blocks:
            x = blk(x)
        n = t.shape[1]
        x = self.norm(x[:, n : n + QUERIES])
        return self.shift(x[:, 0]), self.inventory(x[:, 1]).view(b, len(ITEMS), MAX_COUNT + 1)


class Painter(nn.Module):
    def __init__(self, cfg: ImaginatorConfig):
        super().__init__()
        self.text = text_module(cfg)
        self.horizon = nn.Embedding(cfg.max_horizon + 1, cfg.dim)
        self.instructed = nn.Embedding(2, cfg.dim)
        self.tokens = nn.Embedding(cfg.codes + 1, cfg.dim)  # sub-goal tiles + MASK
        self.canvas = nn.Embedding(cfg.codes + 2, cfg.dim)  # canvas tiles + UNKNOWN + NULL
        self.pos = nn.Parameter(torch.randn(WORLD_TILES, cfg.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(cfg.dim, cfg.heads, cfg.mlp) for _ in range(cfg.painter_layers))
        self.norm = nn.LayerNorm(cfg.dim)
        self.head = nn.Linear(cfg.dim, cfg.codes)

    def forward(self, x_t: torch.Tensor, canvas: torch.Tensor, text: torch.Tensor, keep_text: torch.Tensor,
                k: torch.Tensor, instructed: torch.Tensor):
        t = conditions(self, text, keep_text, k, instructed)
        x = torch.cat([t, self.tokens(x_t) + self.canvas(canvas) + self.pos[None]], 1)
        for blk in self.blocks:
            x = blk(x)
        return self.head(self.norm(x[:, t.shape[1] :]))


class Imaginator(nn.Module):
    def __init__(self, cfg: ImaginatorConfig):
        super().__init__()
        self.cfg = cfg
        self.motion = Motion(cfg)
        self.painter = Painter(cfg)


# -- the shift ----------------------------------------------------------------------------
def shift_class(d: np.ndarray, max_shift: int) -> np.ndarray:
    """[N, 2] displacement (dx, dy) in tiles → class index (clipped to ±max_shift)."""
    d = np.clip(d, -max_shift, max_shift) + max_shift
    return (d[:, 1] * (2 * max_shift + 1) + d[:, 0]).astype(np.int64)


def class_shift(c: np.ndarray, max_shift: int) -> np.ndarray:
    side = 2 * max_shift + 1
    return np.stack([c % side, c // side], 1) - max_shift


def shifted_canvas(cur: np.ndarray, d: np.ndarray, unknown: int) -> np.ndarray:
    """The current world view [N, 81] seen from a player moved by ``d`` [N, 2] (dx, dy):
    canvas[r, c] = cur[r + dy, c + dx], ``unknown`` where that is outside the view."""
    n = len(cur)
    world = cur[:, :WORLD_TILES].reshape(n, WORLD_ROWS, GRID)
    r = np.arange(WORLD_ROWS)[None, :, None] + d[:, 1, None, None]
    c = np.arange(GRID)[None, None, :] + d[:, 0, None, None]
    ok = (r >= 0) & (r < WORLD_ROWS) & (c >= 0) & (c < GRID)
    rows = np.broadcast_to(np.arange(n)[:, None, None], ok.shape)
    out = np.where(ok, world[rows, np.clip(r, 0, WORLD_ROWS - 1), np.clip(c, 0, GRID - 1)], unknown)
    return out.reshape(n, WORLD_TILES)


def unmask_schedule(steps: int) -> list[int]:
    """Tiles still masked after each decoding round (cosine schedule, 0 after the last)."""
    return [int(math.floor(WORLD_TILES * math.cos(math.pi / 2 * (s + 1) / steps))) for s in range(steps)]


@torch.no_grad()
def imagine(net: Imaginator, cur: np.ndarray, text: np.ndarray, k: np.ndarray, steps: int = 4,
            text_scale: float = 1.0, image_scale: float = 1.0, change_threshold: float | None = None,
            cur_counts: np.ndarray | None = None, instructed: np.ndarray | None = None,
            paint: bool = True) -> dict[str, np.ndarray]:
    """Deterministic imagination for a batch: current tokens [N, 81], sentence embeddings
    [N, 384], horizons [N] (steps ahead) → world tokens [N, 63], shift [N, 2], inventory
    counts [N, 16]. Without ``paint`` only ``motion`` runs and the world is the shifted canvas
    (``UNKNOWN`` where revealed): shift and counts are the same.

    With ``change_threshold`` τ and the current counts (``cur_counts`` [N, 16], −1 where
    unknown), an item's count changes only where the predicted probability that it differs
    from the current one is at least τ (then to the likeliest other count): training weights
    changed counts up, so plain argmax over-predicts change (τ is chosen on validation)."""
    cfg = net.cfg
    n = len(cur)
    cur_t = torch.as_tensor(cur, dtype=torch.long)
    text_t = torch.as_tensor(text, dtype=torch.float32)
    k_t = torch.as_tensor(np.clip(k, 0, cfg.max_horizon), dtype=torch.long)
    yes, no = torch.ones(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)
    ins = yes if instructed is None else torch.as_tensor(instructed, dtype=torch.bool)
    shift_logits, inv_logits = net.motion(cur_t, text_t, yes, k_t, ins)
    if text_scale != 1.0:
        s_u, i_u = net.motion(cur_t, text_t, no, k_t, ins)
        shift_logits = s_u + text_scale * (shift_logits - s_u)
        inv_logits = i_u + text_scale * (inv_logits - i_u)
    shift = class_shift(shift_logits.argmax(-1).numpy(), cfg.max_shift)
    counts = inv_logits.argmax(-1).numpy()
    if change_threshold is not None and cur_counts is not None:
        prob = inv_logits.softmax(-1).numpy()
        known = cur_counts >= 0
        cc = np.clip(cur_counts, 0, MAX_COUNT)
        stay = np.take_along_axis(prob, cc[..., None], -1)[..., 0]
        other = np.where(np.arange(MAX_COUNT + 1) == cc[..., None], -np.inf, inv_logits.numpy()).argmax(-1)
        counts = np.where(known, np.where(1 - stay >= change_threshold, other, cc), counts)
    canvas = torch.as_tensor(shifted_canvas(cur, shift, cfg.unknown_id), dtype=torch.long)
    if not paint:
        return {"world": canvas.numpy(), "shift": shift, "inventory": counts}
    null = torch.full_like(canvas, cfg.null_id)
    x = torch.full((n, WORLD_TILES), cfg.mask_id, dtype=torch.long)
    for left in unmask_schedule(steps):
        logits = guided_painter(net, x, canvas, null, text_t, k_t, ins, yes, no, text_scale, image_scale)
        prob = logits.softmax(-1)
        conf, pred = prob.max(-1)
        masked = x == cfg.mask_id
        # Order by confidence in steps of 1e-4, ties to the lower position: equal contexts give
        # confidences equal up to float noise, which must not decide the order.
        conf = torch.where(masked, torch.floor(conf * 1e4), torch.full_like(conf, -1.0))
        n_reveal = masked.sum(1) - left  # tiles to reveal this round
        order = torch.sort(conf, dim=1, descending=True, stable=True).indices
        rank = torch.empty_like(order)
        rank.scatter_(1, order, torch.arange(WORLD_TILES).expand(n, -1).contiguous())
        reveal = masked & (rank < n_reveal[:, None])
        x = torch.where(reveal, pred, x)
    return {"world": x.numpy(), "shift": shift, "inventory": counts}


def guided_painter(net, x, canvas, null, text, k, instructed, yes, no, text_scale, image_scale):
    """IP2P's dual guidance: ε(∅,∅) + s_I (ε(I,∅) − ε(∅,∅)) + s_T (ε(I,T) − ε(I,∅)) on logits."""
    full = net.painter(x, canvas, text, yes, k, instructed)
    if text_scale == 1.0 and image_scale == 1.0:
        return full
    no_text = net.painter(x, canvas, text, no, k, instructed)
    out = no_text + text_scale * (full - no_text)
    if image_scale != 1.0:
        nothing = net.painter(x, null, text, no, k, instructed)
        out = out + (image_scale - 1.0) * (no_text - nothing)
    return out
