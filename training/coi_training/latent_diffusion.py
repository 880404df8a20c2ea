"""The `latent-diffusion` Imaginator: the paper's own design (InstructPix2Pix), as the reference row.

A small VAE maps a 64×64 frame to a 4×16×16 latent (``vae.encoder`` / ``vae.decoder``); a latent
UNet (``unet``) denoises the sub-goal's latent with the current frame's latent concatenated to its
input (IP2P's 8 input channels) and cross-attends to the same condition tokens as the `coi`
Imaginator (the instruction's all-MiniLM-L6-v2 sentence embedding as ``text_tokens`` tokens, the
horizon k, whether the instruction is being followed). Epsilon prediction on a 1000-step
scaled-linear schedule (Stable Diffusion's), DDIM sampling in a few steps, IP2P's dual
classifier-free guidance; training drops the text, the image, or both, 5% each.

Frames are the *unlit* frames of the tile tokenizer (`tiles.py`): lighting is factored out for
both Imaginators, so the comparison is about continuous latents against tokens, not about
night noise. The runtime lights the imagined frame as the current one.

The Rust twin is ``models/src/latent_diffusion.rs``; module names here are its ``vb.pp`` paths.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class LatentDiffusionConfig:
    latent: int = 4  # latent channels
    vae_widths: tuple[int, int] = (32, 64)  # VAE channels at 32² and 16²
    unet_widths: tuple[int, int] = (48, 96)  # UNet channels at 16² and at 8² / 4²
    dim: int = 128  # condition tokens
    heads: int = 4
    text_dim: int = 384
    text_tokens: int = 4
    max_horizon: int = 16
    timesteps: int = 1000
    beta_start: float = 0.00085
    beta_end: float = 0.012
    latent_scale: float = 1.0  # multiplies the VAE's latent to unit variance (set after the VAE trains)

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "LatentDiffusionConfig":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def groups(channels: int) -> int:
    return 8 if channels % 8 == 0 else 4


class ResBlock(nn.Module):
    """``norm1`` → SiLU → ``conv1`` (+ ``time`` of the step embedding) → ``norm2`` → SiLU → ``conv2``,
    plus ``skip`` (1×1) when the width changes."""

    def __init__(self, cin: int, cout: int, temb: int = 0):
        super().__init__()
        self.norm1 = nn.GroupNorm(groups(cin), cin)
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1)
        self.time = nn.Linear(temb, cout) if temb else None
        self.norm2 = nn.GroupNorm(groups(cout), cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        self.skip = nn.Conv2d(cin, cout, 1) if cin != cout else None

    def forward(self, x: torch.Tensor, t: torch.Tensor | None = None) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        if self.time is not None:
            h = h + self.time(F.silu(t))[:, :, None, None]
        h = self.conv2(F.silu(self.norm2(h)))
        return h + (x if self.skip is None else self.skip(x))


class Encoder(nn.Module):
    """64² × 3 → (pixel-unshuffle ×2) 32² × 12 → ``conv_in``, ``res0`` → ``down`` → 16²: ``res1``
    → ``conv_out`` (mean, log-variance). Nothing runs at 64²: on two CPU cores that level alone
    cost more than the rest."""

    def __init__(self, cfg: LatentDiffusionConfig):
        super().__init__()
        a, b = cfg.vae_widths
        self.conv_in = nn.Conv2d(12, a, 3, padding=1)
        self.res0 = ResBlock(a, a)
        self.down = nn.Conv2d(a, b, 3, stride=2, padding=1)
        self.res1 = ResBlock(b, b)
        self.norm_out = nn.GroupNorm(groups(b), b)
        self.conv_out = nn.Conv2d(b, 2 * cfg.latent, 3, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.res0(self.conv_in(F.pixel_unshuffle(x, 2)))
        h = self.res1(self.down(h))
        mean, logvar = self.conv_out(F.silu(self.norm_out(h))).chunk(2, 1)
        return mean, logvar.clamp(-30, 20)


class Decoder(nn.Module):
    """16²: ``conv_in``, ``res0`` → ×2 nearest, ``up`` → 32²: ``res1`` → ``conv_out`` (12
    channels) → pixel-shuffle ×2 → 64² × 3."""

    def __init__(self, cfg: LatentDiffusionConfig):
        super().__init__()
        a, b = cfg.vae_widths
        self.conv_in = nn.Conv2d(cfg.latent, b, 3, padding=1)
        self.res0 = ResBlock(b, b)
        self.up = nn.Conv2d(b, a, 3, padding=1)
        self.res1 = ResBlock(a, a)
        self.norm_out = nn.GroupNorm(groups(a), a)
        self.conv_out = nn.Conv2d(a, 12, 3, padding=1)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        h = self.res0(self.conv_in(z))
        h = self.res1(self.up(F.interpolate(h, scale_factor=2.0, mode="nearest")))
        return F.pixel_shuffle(self.conv_out(F.silu(self.norm_out(h))), 2)


class Vae(nn.Module):
    def __init__(self, cfg: LatentDiffusionConfig):
        super().__init__()
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)


def to_unit(frames: np.ndarray) -> torch.Tensor:
    """[N, 64, 64, 3] uint8 → [N, 3, 64, 64] in [−1, 1]."""
    return torch.as_tensor(frames).permute(0, 3, 1, 2).float() / 127.5 - 1.0


def to_pixels(x: torch.Tensor) -> np.ndarray:
    """[N, 3, 64, 64] in [−1, 1] → [N, 64, 64, 3] uint8 (rounded, clamped)."""
    return ((x.clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8).permute(0, 2, 3, 1).numpy()


class Attention(nn.Module):
    """Multi-head attention from a feature map to ``context`` tokens (itself when None):
    ``q``, ``k``, ``v``, ``out``."""

    def __init__(self, dim: int, context: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.k = nn.Linear(context, dim)
        self.v = nn.Linear(context, dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        h = self.heads
        q = self.q(x).view(b, n, h, d // h).transpose(1, 2)
        k = self.k(ctx).view(b, -1, h, d // h).transpose(1, 2)
        v = self.v(ctx).view(b, -1, h, d // h).transpose(1, 2)
        att = (q @ k.transpose(-1, -2)) / math.sqrt(d // h)
        return self.out((att.softmax(-1) @ v).transpose(1, 2).reshape(b, n, d))


class Transformer(nn.Module):
    """On a feature map: ``norm1`` → self-attention ``attn1``, ``norm2`` → cross-attention
    ``attn2`` to the condition tokens, ``norm3`` → ``mlp.{fc1,fc2}`` (GELU), each residual."""

    def __init__(self, dim: int, context: int, heads: int):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn1 = Attention(dim, dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        self.attn2 = Attention(dim, context, heads)
        self.norm3 = nn.LayerNorm(dim)
        self.mlp = nn.ModuleDict({"fc1": nn.Linear(dim, 2 * dim), "fc2": nn.Linear(2 * dim, dim)})

    def forward(self, x: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        b, c, hh, ww = x.shape
        s = x.flatten(2).transpose(1, 2)
        n = self.norm1(s)
        s = s + self.attn1(n, n)
        s = s + self.attn2(self.norm2(s), ctx)
        s = s + self.mlp["fc2"](F.gelu(self.mlp["fc1"](self.norm3(s))))
        return s.transpose(1, 2).reshape(b, c, hh, ww)


def timestep_features(t: torch.Tensor, dim: int) -> torch.Tensor:
    """Sinusoidal features of the diffusion step: [cos | sin] of t · 10000^(−i/half)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
    a = t.float()[:, None] * freqs[None]
    return torch.cat([torch.cos(a), torch.sin(a)], 1)


class UNet(nn.Module):
    """ε(z_t, current latent, t, conditions): 16² (``res_in``, ``res_out``) ↔ 8² (``res_down``,
    ``attn_down``, ``res_up``, ``attn_up``) ↔ 4² (``mid``)."""

    def __init__(self, cfg: LatentDiffusionConfig):
        super().__init__()
        self.cfg = cfg
        a, b = cfg.unet_widths
        temb = 4 * a
        self.time = nn.ModuleDict({"fc1": nn.Linear(a, temb), "fc2": nn.Linear(temb, temb)})
        self.text = nn.Linear(cfg.text_dim, cfg.text_tokens * cfg.dim)
        self.null_text = nn.Parameter(torch.zeros(cfg.text_tokens, cfg.dim))
        self.horizon = nn.Embedding(cfg.max_horizon + 1, cfg.dim)
        self.instructed = nn.Embedding(2, cfg.dim)
        self.conv_in = nn.Conv2d(2 * cfg.latent, a, 3, padding=1)
        self.res_in = ResBlock(a, a, temb)
        self.down0 = nn.Conv2d(a, b, 3, stride=2, padding=1)
        self.res_down = ResBlock(b, b, temb)
        self.attn_down = Transformer(b, cfg.dim, cfg.heads)
        self.down1 = nn.Conv2d(b, b, 3, stride=2, padding=1)
        self.mid_res0 = ResBlock(b, b, temb)
        self.mid_attn = Transformer(b, cfg.dim, cfg.heads)
        self.mid_res1 = ResBlock(b, b, temb)
        self.up0 = nn.Conv2d(b, b, 3, padding=1)  # after ×2 nearest upsampling
        self.res_up = ResBlock(2 * b, b, temb)
        self.attn_up = Transformer(b, cfg.dim, cfg.heads)
        self.up1 = nn.Conv2d(b, a, 3, padding=1)
        self.res_out = ResBlock(2 * a, a, temb)
        self.norm_out = nn.GroupNorm(groups(a), a)
        self.conv_out = nn.Conv2d(a, cfg.latent, 3, padding=1)

    def context(self, text: torch.Tensor, keep_text: torch.Tensor, k: torch.Tensor,
                instructed: torch.Tensor) -> torch.Tensor:
        """The condition tokens: instruction (or ``null_text``), horizon, instructed."""
        cfg = self.cfg
        t = self.text(text).view(-1, cfg.text_tokens, cfg.dim)
        t = torch.where(keep_text[:, None, None], t, self.null_text[None].expand_as(t))
        return torch.cat([t, self.horizon(k)[:, None], self.instructed(instructed.long())[:, None]], 1)

    def forward(self, z_t: torch.Tensor, cond: torch.Tensor, t: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        a = self.cfg.unet_widths[0]
        e = self.time["fc2"](F.silu(self.time["fc1"](timestep_features(t, a))))
        h0 = self.res_in(self.conv_in(torch.cat([z_t, cond], 1)), e)
        h1 = self.attn_down(self.res_down(self.down0(h0), e), ctx)
        m = self.mid_res1(self.mid_attn(self.mid_res0(self.down1(h1), e), ctx), e)
        u = self.up0(F.interpolate(m, scale_factor=2.0, mode="nearest"))
        u = self.attn_up(self.res_up(torch.cat([u, h1], 1), e), ctx)
        u = self.up1(F.interpolate(u, scale_factor=2.0, mode="nearest"))
        u = self.res_out(torch.cat([u, h0], 1), e)
        return self.conv_out(F.silu(self.norm_out(u)))


class LatentDiffusion(nn.Module):
    def __init__(self, cfg: LatentDiffusionConfig):
        super().__init__()
        self.cfg = cfg
        self.vae = Vae(cfg)
        self.unet = UNet(cfg)

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """Frames in [−1, 1] → scaled latents (the encoder's mean: deterministic)."""
        return self.vae.encoder(frames)[0] * self.cfg.latent_scale

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        return self.vae.decoder(z / self.cfg.latent_scale)


def alphas_cumprod(cfg: LatentDiffusionConfig) -> torch.Tensor:
    """ᾱ_t of Stable Diffusion's scaled-linear schedule, t = 0 … timesteps − 1 (float64)."""
    betas = torch.linspace(cfg.beta_start ** 0.5, cfg.beta_end ** 0.5, cfg.timesteps, dtype=torch.float64) ** 2
    return torch.cumprod(1 - betas, 0)


def ddim_timesteps(cfg: LatentDiffusionConfig, steps: int) -> list[int]:
    """The steps DDIM visits, descending (evenly spaced, "leading" as diffusers' default)."""
    stride = cfg.timesteps // steps
    return [i * stride for i in range(steps)][::-1]


@torch.no_grad()
def imagine(net: LatentDiffusion, cur_frames: np.ndarray, text: np.ndarray, k: np.ndarray, steps: int = 10,
            text_scale: float = 1.0, image_scale: float = 1.0, noise: torch.Tensor | None = None,
            instructed: np.ndarray | None = None) -> np.ndarray:
    """Unlit current frames [N, 64, 64, 3] uint8 → imagined unlit sub-goal frames (same shape).

    DDIM (η = 0) from ``noise`` [N, latent, 16, 16] (default: Gaussian, seed 0); IP2P's dual guidance
    ε(∅,∅) + s_I (ε(I,∅) − ε(∅,∅)) + s_T (ε(I,T) − ε(I,∅)), where ∅ for the image is a zero latent."""
    cfg = net.cfg
    n = len(cur_frames)
    ac = alphas_cumprod(cfg)
    cond = net.encode(to_unit(cur_frames))
    text_t = torch.as_tensor(text, dtype=torch.float32)
    k_t = torch.as_tensor(np.clip(k, 0, cfg.max_horizon), dtype=torch.long)
    yes, no = torch.ones(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)
    ins = yes if instructed is None else torch.as_tensor(instructed, dtype=torch.bool)
    ctx = net.unet.context(text_t, yes, k_t, ins)
    ctx_null = net.unet.context(text_t, no, k_t, ins)
    z = torch.randn(n, cfg.latent, 16, 16, generator=torch.Generator().manual_seed(0)) if noise is None else noise
    ts = ddim_timesteps(cfg, steps)
    for i, t in enumerate(ts):
        tt = torch.full((n,), t, dtype=torch.long)
        eps = guided_eps(net, z, cond, tt, ctx, ctx_null, text_scale, image_scale)
        a_t = ac[t].float()
        a_prev = ac[ts[i + 1]].float() if i + 1 < len(ts) else torch.tensor(1.0)
        x0 = (z - (1 - a_t).sqrt() * eps) / a_t.sqrt()
        z = a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps
    return to_pixels(net.decode(z))


def guided_eps(net, z, cond, t, ctx, ctx_null, text_scale, image_scale):
    full = net.unet(z, cond, t, ctx)
    if text_scale == 1.0 and image_scale == 1.0:
        return full
    no_text = net.unet(z, cond, t, ctx_null)
    out = no_text + text_scale * (full - no_text)
    if image_scale != 1.0:
        nothing = net.unet(z, torch.zeros_like(cond), t, ctx_null)
        out = out + (image_scale - 1.0) * (no_text - nothing)
    return out
