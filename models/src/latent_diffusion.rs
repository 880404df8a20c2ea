//! The `latent-diffusion` Imaginator: the paper's own design (InstructPix2Pix) as the reference
//! row. Mirrors `training/coi_training/latent_diffusion.py` name for name:
//!
//! - `vae.encoder` / `vae.decoder`: a 64×64 unlit frame ↔ a 4×16×16 latent (the encoder's mean,
//!   times `latent_scale`);
//! - `unet`: ε(z_t, current latent, t, condition tokens), the current latent concatenated to
//!   its input, cross-attention to the instruction (`text` of the MiniLM sentence embedding,
//!   `null_text` when dropped), the horizon and whether the instruction is followed;
//! - DDIM (η = 0) on Stable Diffusion's scaled-linear schedule with IP2P's dual guidance.
//!
//! Sampling starts from noise the caller gives, so an imagination is a function of its inputs
//! (golden vectors).

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::{
    Conv2d, Conv2dConfig, Embedding, GroupNorm, LayerNorm, Linear, VarBuilder, conv2d, embedding,
    group_norm, layer_norm, linear,
};
use serde::{Deserialize, Serialize};

/// Side of the latent grid (64 / 4).
pub const LATENT_SIDE: usize = 16;
/// Side of a frame.
const FRAME_SIDE: usize = 64;

/// Sizes and schedule of the model (`latent_diffusion.json`'s `config`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentDiffusionConfig {
    /// Latent channels.
    pub latent: usize,
    /// VAE channels at 32² and 16².
    pub vae_widths: [usize; 2],
    /// UNet channels at 16² and at 8² / 4².
    pub unet_widths: [usize; 2],
    /// Width of the condition tokens.
    pub dim: usize,
    /// Attention heads.
    pub heads: usize,
    /// Sentence embedding size (MiniLM: 384).
    pub text_dim: usize,
    /// Tokens the instruction becomes.
    pub text_tokens: usize,
    /// Largest horizon k (steps ahead) the `horizon` embedding knows.
    pub max_horizon: usize,
    /// Diffusion steps of the training schedule.
    pub timesteps: usize,
    /// β of the first step.
    pub beta_start: f64,
    /// β of the last step.
    pub beta_end: f64,
    /// Multiplies the encoder's mean to unit variance.
    pub latent_scale: f64,
}

/// How to sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sampling {
    /// DDIM steps.
    pub steps: usize,
    /// Classifier-free guidance on the instruction (1: none).
    pub text_scale: f32,
    /// Classifier-free guidance on the current frame (1: none).
    pub image_scale: f32,
}

fn groups(channels: usize) -> usize {
    if channels.is_multiple_of(8) { 8 } else { 4 }
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, vb: VarBuilder) -> Result<Conv2d> {
    let cfg = Conv2dConfig {
        padding: k / 2,
        stride,
        ..Default::default()
    };
    conv2d(cin, cout, k, cfg, vb)
}

fn norm(c: usize, vb: VarBuilder) -> Result<GroupNorm> {
    group_norm(groups(c), c, 1e-5, vb)
}

fn upsample(x: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    x.upsample_nearest2d(2 * h, 2 * w)
}

#[derive(Debug)]
struct ResBlock {
    norm1: GroupNorm,
    conv1: Conv2d,
    time: Option<Linear>,
    norm2: GroupNorm,
    conv2: Conv2d,
    skip: Option<Conv2d>,
}

impl ResBlock {
    fn load(cin: usize, cout: usize, temb: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            norm1: norm(cin, vb.pp("norm1"))?,
            conv1: conv(cin, cout, 3, 1, vb.pp("conv1"))?,
            time: (temb > 0)
                .then(|| linear(temb, cout, vb.pp("time")))
                .transpose()?,
            norm2: norm(cout, vb.pp("norm2"))?,
            conv2: conv(cout, cout, 3, 1, vb.pp("conv2"))?,
            skip: (cin != cout)
                .then(|| conv(cin, cout, 1, 1, vb.pp("skip")))
                .transpose()?,
        })
    }

    fn forward(&self, x: &Tensor, t: Option<&Tensor>) -> Result<Tensor> {
        let mut h = self.conv1.forward(&self.norm1.forward(x)?.silu()?)?;
        if let (Some(time), Some(t)) = (&self.time, t) {
            h = h.broadcast_add(&time.forward(&t.silu()?)?.unsqueeze(2)?.unsqueeze(3)?)?;
        }
        let h = self.conv2.forward(&self.norm2.forward(&h)?.silu()?)?;
        match &self.skip {
            Some(s) => h + s.forward(x)?,
            None => h + x,
        }
    }
}

/// 64² × 3 → (pixel-unshuffle ×2) 32² × 12 → `conv_in`, `res0` → `down` → 16²: `res1` →
/// `conv_out` (mean, log-variance; the mean is the latent).
#[derive(Debug)]
struct Encoder {
    conv_in: Conv2d,
    res0: ResBlock,
    down: Conv2d,
    res1: ResBlock,
    norm_out: GroupNorm,
    conv_out: Conv2d,
    latent: usize,
}

impl Encoder {
    fn load(vb: VarBuilder, cfg: &LatentDiffusionConfig) -> Result<Self> {
        let [a, b] = cfg.vae_widths;
        Ok(Self {
            conv_in: conv(12, a, 3, 1, vb.pp("conv_in"))?,
            res0: ResBlock::load(a, a, 0, vb.pp("res0"))?,
            down: conv(a, b, 3, 2, vb.pp("down"))?,
            res1: ResBlock::load(b, b, 0, vb.pp("res1"))?,
            norm_out: norm(b, vb.pp("norm_out"))?,
            conv_out: conv(b, 2 * cfg.latent, 3, 1, vb.pp("conv_out"))?,
            latent: cfg.latent,
        })
    }

    /// The latent mean of frames in [−1, 1].
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = candle_nn::ops::pixel_unshuffle(x, 2)?;
        let h = self.res0.forward(&self.conv_in.forward(&x)?, None)?;
        let h = self.res1.forward(&self.down.forward(&h)?, None)?;
        self.conv_out
            .forward(&self.norm_out.forward(&h)?.silu()?)?
            .narrow(1, 0, self.latent)
    }
}

/// 16²: `conv_in`, `res0` → ×2 nearest, `up` → 32²: `res1` → `conv_out` (12 channels) →
/// pixel-shuffle ×2 → 64² × 3.
#[derive(Debug)]
struct Decoder {
    conv_in: Conv2d,
    res0: ResBlock,
    up: Conv2d,
    res1: ResBlock,
    norm_out: GroupNorm,
    conv_out: Conv2d,
}

impl Decoder {
    fn load(vb: VarBuilder, cfg: &LatentDiffusionConfig) -> Result<Self> {
        let [a, b] = cfg.vae_widths;
        Ok(Self {
            conv_in: conv(cfg.latent, b, 3, 1, vb.pp("conv_in"))?,
            res0: ResBlock::load(b, b, 0, vb.pp("res0"))?,
            up: conv(b, a, 3, 1, vb.pp("up"))?,
            res1: ResBlock::load(a, a, 0, vb.pp("res1"))?,
            norm_out: norm(a, vb.pp("norm_out"))?,
            conv_out: conv(a, 12, 3, 1, vb.pp("conv_out"))?,
        })
    }

    fn forward(&self, z: &Tensor) -> Result<Tensor> {
        let h = self.res0.forward(&self.conv_in.forward(z)?, None)?;
        let h = self.res1.forward(&self.up.forward(&upsample(&h)?)?, None)?;
        let h = self.conv_out.forward(&self.norm_out.forward(&h)?.silu()?)?;
        candle_nn::ops::pixel_shuffle(&h, 2)
    }
}

#[derive(Debug)]
struct Attention {
    heads: usize,
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
}

impl Attention {
    fn load(dim: usize, context: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            heads,
            q: linear(dim, dim, vb.pp("q"))?,
            k: linear(context, dim, vb.pp("k"))?,
            v: linear(context, dim, vb.pp("v"))?,
            out: linear(dim, dim, vb.pp("out"))?,
        })
    }

    fn forward(&self, x: &Tensor, ctx: &Tensor) -> Result<Tensor> {
        let (b, n, d) = x.dims3()?;
        let m = ctx.dim(1)?;
        let dh = d / self.heads;
        let split = |t: Tensor, len: usize| -> Result<Tensor> {
            t.reshape((b, len, self.heads, dh))?
                .transpose(1, 2)?
                .contiguous()
        };
        let q = split(self.q.forward(x)?, n)?;
        let k = split(self.k.forward(ctx)?, m)?;
        let v = split(self.v.forward(ctx)?, m)?;
        let att = (q.matmul(&k.t()?.contiguous()?)? / (dh as f64).sqrt())?;
        let att = candle_nn::ops::softmax_last_dim(&att)?;
        let h = att.matmul(&v)?.transpose(1, 2)?.reshape((b, n, d))?;
        self.out.forward(&h)
    }
}

#[derive(Debug)]
struct Transformer {
    norm1: LayerNorm,
    attn1: Attention,
    norm2: LayerNorm,
    attn2: Attention,
    norm3: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

impl Transformer {
    fn load(dim: usize, context: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            norm1: layer_norm(dim, 1e-5, vb.pp("norm1"))?,
            attn1: Attention::load(dim, dim, heads, vb.pp("attn1"))?,
            norm2: layer_norm(dim, 1e-5, vb.pp("norm2"))?,
            attn2: Attention::load(dim, context, heads, vb.pp("attn2"))?,
            norm3: layer_norm(dim, 1e-5, vb.pp("norm3"))?,
            fc1: linear(dim, 2 * dim, vb.pp("mlp").pp("fc1"))?,
            fc2: linear(2 * dim, dim, vb.pp("mlp").pp("fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor, ctx: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let s = x.flatten_from(2)?.transpose(1, 2)?.contiguous()?;
        let n = self.norm1.forward(&s)?;
        let s = (&s + self.attn1.forward(&n, &n)?)?;
        let s = (&s + self.attn2.forward(&self.norm2.forward(&s)?, ctx)?)?;
        let m = self
            .fc2
            .forward(&self.fc1.forward(&self.norm3.forward(&s)?)?.gelu_erf()?)?;
        (s + m)?.transpose(1, 2)?.reshape((b, c, h, w))
    }
}

/// Sinusoidal features of the diffusion steps: [cos | sin] of t · 10000^(−i/half).
fn timestep_features(t: &[u32], dim: usize) -> Result<Tensor> {
    let half = dim / 2;
    let freqs: Vec<f32> = (0..half)
        .map(|i| (-(10000f32).ln() * i as f32 / half as f32).exp())
        .collect();
    let mut v = Vec::with_capacity(t.len() * dim);
    for &s in t {
        let a: Vec<f32> = freqs.iter().map(|f| s as f32 * f).collect();
        v.extend(a.iter().map(|x| x.cos()));
        v.extend(a.iter().map(|x| x.sin()));
    }
    Tensor::from_vec(v, (t.len(), dim), &Device::Cpu)
}

#[derive(Debug)]
struct UNet {
    cfg: LatentDiffusionConfig,
    fc1: Linear,
    fc2: Linear,
    text: Linear,
    null_text: Tensor,
    horizon: Embedding,
    instructed: Embedding,
    conv_in: Conv2d,
    res_in: ResBlock,
    down0: Conv2d,
    res_down: ResBlock,
    attn_down: Transformer,
    down1: Conv2d,
    mid_res0: ResBlock,
    mid_attn: Transformer,
    mid_res1: ResBlock,
    up0: Conv2d,
    res_up: ResBlock,
    attn_up: Transformer,
    up1: Conv2d,
    res_out: ResBlock,
    norm_out: GroupNorm,
    conv_out: Conv2d,
}

impl UNet {
    fn load(vb: VarBuilder, cfg: &LatentDiffusionConfig) -> Result<Self> {
        let [a, b] = cfg.unet_widths;
        let temb = 4 * a;
        let (d, h) = (cfg.dim, cfg.heads);
        Ok(Self {
            cfg: cfg.clone(),
            fc1: linear(a, temb, vb.pp("time").pp("fc1"))?,
            fc2: linear(temb, temb, vb.pp("time").pp("fc2"))?,
            text: linear(cfg.text_dim, cfg.text_tokens * d, vb.pp("text"))?,
            null_text: vb.get((cfg.text_tokens, d), "null_text")?,
            horizon: embedding(cfg.max_horizon + 1, d, vb.pp("horizon"))?,
            instructed: embedding(2, d, vb.pp("instructed"))?,
            conv_in: conv(2 * cfg.latent, a, 3, 1, vb.pp("conv_in"))?,
            res_in: ResBlock::load(a, a, temb, vb.pp("res_in"))?,
            down0: conv(a, b, 3, 2, vb.pp("down0"))?,
            res_down: ResBlock::load(b, b, temb, vb.pp("res_down"))?,
            attn_down: Transformer::load(b, d, h, vb.pp("attn_down"))?,
            down1: conv(b, b, 3, 2, vb.pp("down1"))?,
            mid_res0: ResBlock::load(b, b, temb, vb.pp("mid_res0"))?,
            mid_attn: Transformer::load(b, d, h, vb.pp("mid_attn"))?,
            mid_res1: ResBlock::load(b, b, temb, vb.pp("mid_res1"))?,
            up0: conv(b, b, 3, 1, vb.pp("up0"))?,
            res_up: ResBlock::load(2 * b, b, temb, vb.pp("res_up"))?,
            attn_up: Transformer::load(b, d, h, vb.pp("attn_up"))?,
            up1: conv(b, a, 3, 1, vb.pp("up1"))?,
            res_out: ResBlock::load(2 * a, a, temb, vb.pp("res_out"))?,
            norm_out: norm(a, vb.pp("norm_out"))?,
            conv_out: conv(a, cfg.latent, 3, 1, vb.pp("conv_out"))?,
        })
    }

    /// Condition tokens `[B, text_tokens + 2, dim]`: the instruction (or `null_text` where
    /// `keep` is false), the horizon, instructed.
    fn context(
        &self,
        text: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<Tensor> {
        let (n, d) = (self.cfg.text_tokens, self.cfg.dim);
        let t = self.text.forward(text)?.reshape(((), n, d))?;
        let rows = keep
            .iter()
            .enumerate()
            .map(|(i, &keep)| {
                if keep {
                    t.narrow(0, i, 1)
                } else {
                    self.null_text.unsqueeze(0)
                }
            })
            .collect::<Result<Vec<_>>>()?;
        let t = Tensor::cat(&rows, 0)?;
        let h = self.horizon.forward(k)?.unsqueeze(1)?;
        let ins = self.instructed.forward(instructed)?.unsqueeze(1)?;
        Tensor::cat(&[&t, &h, &ins], 1)
    }

    fn forward(&self, z_t: &Tensor, cond: &Tensor, t: &[u32], ctx: &Tensor) -> Result<Tensor> {
        let a = self.cfg.unet_widths[0];
        let e = self
            .fc2
            .forward(&self.fc1.forward(&timestep_features(t, a)?)?.silu()?)?;
        let e = Some(&e);
        let h0 = self
            .res_in
            .forward(&self.conv_in.forward(&Tensor::cat(&[z_t, cond], 1)?)?, e)?;
        let h1 = self
            .attn_down
            .forward(&self.res_down.forward(&self.down0.forward(&h0)?, e)?, ctx)?;
        let m = self.mid_res0.forward(&self.down1.forward(&h1)?, e)?;
        let m = self.mid_res1.forward(&self.mid_attn.forward(&m, ctx)?, e)?;
        let u = self.up0.forward(&upsample(&m)?)?;
        let u = self
            .attn_up
            .forward(&self.res_up.forward(&Tensor::cat(&[&u, &h1], 1)?, e)?, ctx)?;
        let u = self.up1.forward(&upsample(&u)?)?;
        let u = self.res_out.forward(&Tensor::cat(&[&u, &h0], 1)?, e)?;
        self.conv_out.forward(&self.norm_out.forward(&u)?.silu()?)
    }
}

/// The latent-diffusion Imaginator.
#[derive(Debug)]
pub struct LatentDiffusion {
    cfg: LatentDiffusionConfig,
    encoder: Encoder,
    decoder: Decoder,
    unet: UNet,
    alphas_cumprod: Vec<f64>,
}

/// ᾱ_t of the scaled-linear schedule, t = 0 … timesteps − 1.
fn alphas_cumprod(cfg: &LatentDiffusionConfig) -> Vec<f64> {
    let (a, b) = (cfg.beta_start.sqrt(), cfg.beta_end.sqrt());
    let n = cfg.timesteps;
    let mut prod = 1.0;
    (0..n)
        .map(|i| {
            let s = a + (b - a) * i as f64 / (n - 1).max(1) as f64;
            prod *= 1.0 - s * s;
            prod
        })
        .collect()
}

/// The steps DDIM visits, descending (evenly spaced, "leading").
pub fn ddim_timesteps(timesteps: usize, steps: usize) -> Vec<usize> {
    let stride = timesteps / steps.max(1);
    (0..steps.max(1)).rev().map(|i| i * stride).collect()
}

/// A frame `[y][x][c]` u8 → `[1, 3, 64, 64]` in [−1, 1].
pub fn frame_tensor(pixels: &[u8]) -> Result<Tensor> {
    let v: Vec<f32> = pixels.iter().map(|&p| f32::from(p) / 127.5 - 1.0).collect();
    Tensor::from_vec(v, (1, FRAME_SIDE, FRAME_SIDE, 3), &Device::Cpu)?.permute((0, 3, 1, 2))
}

/// `[1, 3, 64, 64]` in [−1, 1] → a frame `[y][x][c]` u8 (rounded, clamped).
pub fn frame_pixels(x: &Tensor) -> Result<Vec<u8>> {
    let v = x
        .clamp(-1f32, 1f32)?
        .permute((0, 2, 3, 1))?
        .flatten_all()?
        .to_vec1::<f32>()?;
    Ok(v.iter()
        .map(|&x| ((x + 1.0) * 127.5).round_ties_even() as u8)
        .collect())
}

impl LatentDiffusion {
    /// Builds the model from `vb` (`vae.encoder.*`, `vae.decoder.*`, `unet.*`).
    pub fn load(vb: VarBuilder, cfg: &LatentDiffusionConfig) -> Result<Self> {
        Ok(Self {
            cfg: cfg.clone(),
            encoder: Encoder::load(vb.pp("vae").pp("encoder"), cfg)?,
            decoder: Decoder::load(vb.pp("vae").pp("decoder"), cfg)?,
            unet: UNet::load(vb.pp("unet"), cfg)?,
            alphas_cumprod: alphas_cumprod(cfg),
        })
    }

    /// Opens `latent_diffusion.safetensors` and its card, refusing a bad file.
    pub fn open(path: &std::path::Path) -> std::result::Result<Self, crate::WeightsError> {
        let ckpt = crate::Checkpoint::open(path)?;
        let cfg: LatentDiffusionConfig = ckpt.config()?;
        Self::load(ckpt.var_builder(), &cfg).map_err(|e| ckpt.model_error(e))
    }

    /// The config.
    pub fn config(&self) -> &LatentDiffusionConfig {
        &self.cfg
    }

    /// Frames in [−1, 1] `[B, 3, 64, 64]` → scaled latents `[B, 4, 16, 16]`.
    pub fn encode(&self, x: &Tensor) -> Result<Tensor> {
        self.encoder.forward(x)? * self.cfg.latent_scale
    }

    /// Scaled latents → frames in [−1, 1] (not clamped).
    pub fn decode(&self, z: &Tensor) -> Result<Tensor> {
        self.decoder.forward(&(z / self.cfg.latent_scale)?)
    }

    /// Condition tokens for a batch (`text` `[B, 384]`, `k` and `instructed` `[B]` u32).
    pub fn context(
        &self,
        text: &Tensor,
        keep: &[bool],
        k: &Tensor,
        instructed: &Tensor,
    ) -> Result<Tensor> {
        self.unet.context(text, keep, k, instructed)
    }

    /// The UNet's noise prediction for a batch.
    pub fn eps(&self, z_t: &Tensor, cond: &Tensor, t: &[u32], ctx: &Tensor) -> Result<Tensor> {
        self.unet.forward(z_t, cond, t, ctx)
    }

    /// Imagines the unlit sub-goal frame `k` steps ahead of the unlit frame `cur` (`[y][x][c]`
    /// u8) for the sentence embedding `text`, as the instruction being followed, from `noise`
    /// `[1, 4, 16, 16]`. The three guidance branches (full, no text, neither) run as one batch.
    pub fn imagine(
        &self,
        cur: &[u8],
        text: &[f32],
        k: usize,
        how: Sampling,
        noise: &Tensor,
    ) -> Result<Vec<u8>> {
        let cfg = &self.cfg;
        let cond = self.encode(&frame_tensor(cur)?)?;
        let guide_text = how.text_scale != 1.0 || how.image_scale != 1.0;
        let guide_image = how.image_scale != 1.0;
        let rows = 1 + usize::from(guide_text) + usize::from(guide_image);
        let text_t = Tensor::from_slice(text, (1, text.len()), &Device::Cpu)?;
        let texts = Tensor::cat(&vec![&text_t; rows], 0)?;
        let keep = [true, false, false];
        let k = k.min(cfg.max_horizon) as u32;
        let ks = Tensor::from_slice(&vec![k; rows], rows, &Device::Cpu)?;
        let ins = Tensor::from_slice(&vec![1u32; rows], rows, &Device::Cpu)?;
        let ctx = self.unet.context(&texts, &keep[..rows], &ks, &ins)?;
        let mut conds = vec![cond.clone(); rows.min(2)];
        if guide_image {
            conds.push(cond.zeros_like()?);
        }
        let conds = Tensor::cat(&conds, 0)?;
        let ts = ddim_timesteps(cfg.timesteps, how.steps);
        let mut z = noise.to_dtype(DType::F32)?;
        for (i, &t) in ts.iter().enumerate() {
            let zs = Tensor::cat(&vec![&z; rows], 0)?;
            let eps = self
                .unet
                .forward(&zs, &conds, &vec![t as u32; rows], &ctx)?;
            let full = eps.narrow(0, 0, 1)?;
            let eps = if guide_text {
                let no_text = eps.narrow(0, 1, 1)?;
                let mut out = (&no_text + ((&full - &no_text)? * f64::from(how.text_scale))?)?;
                if guide_image {
                    let nothing = eps.narrow(0, 2, 1)?;
                    out = (out + ((no_text - nothing)? * f64::from(how.image_scale - 1.0))?)?;
                }
                out
            } else {
                full
            };
            // The schedule in f32, as PyTorch computes the update.
            let a_t = self.alphas_cumprod[t] as f32;
            let a_prev = ts
                .get(i + 1)
                .map_or(1.0, |&p| self.alphas_cumprod[p] as f32);
            let x0 = ((&z - (&eps * f64::from((1.0 - a_t).sqrt()))?)? / f64::from(a_t.sqrt()))?;
            z = ((x0 * f64::from(a_prev.sqrt()))? + (eps * f64::from((1.0 - a_prev).sqrt()))?)?;
        }
        frame_pixels(&self.decode(&z)?)
    }
}

/// Noise `[1, latent, 16, 16]` from a standard normal sampler.
pub fn noise_tensor(
    cfg: &LatentDiffusionConfig,
    mut normal: impl FnMut() -> f32,
) -> Result<Tensor> {
    let n = cfg.latent * LATENT_SIDE * LATENT_SIDE;
    let v: Vec<f32> = (0..n).map(|_| normal()).collect();
    Tensor::from_vec(v, (1, cfg.latent, LATENT_SIDE, LATENT_SIDE), &Device::Cpu)
}
