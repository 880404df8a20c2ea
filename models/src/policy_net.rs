//! PolicyNet π(action | frame, goal embedding) and its goal encoder φ.
//!
//! Mirrors `training/coi_training/policy_net.py` name for name:
//! `frame_encoder.conv.{0..3}`, `frame_encoder.proj`, `goal_encoder.conv.{0..3}`,
//! `goal_encoder.proj`, `head.fc1`, `head.fc2`. Frames are uint8 `[B, 64, 64, 3]` as recorded;
//! a zero goal embedding means "no goal" (the unconditional policy).

use candle_core::{DType, Module, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Linear, VarBuilder, conv2d, linear};
use serde::{Deserialize, Serialize};

/// Crafter's 17 actions.
pub const NUM_ACTIONS: usize = 17;

/// Sizes of the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PolicyNetConfig {
    /// Channels of the first convolution (then 2×, 4×, 4×).
    pub width: usize,
    /// Frame feature size.
    pub frame_dim: usize,
    /// Goal embedding size.
    pub goal_dim: usize,
    /// Hidden size of the action head.
    pub hidden: usize,
}

#[derive(Debug)]
struct ConvEncoder {
    conv: Vec<Conv2d>,
    proj: Linear,
}

impl ConvEncoder {
    fn load(vb: VarBuilder, in_channels: usize, width: usize, out_dim: usize) -> Result<Self> {
        let chans = [in_channels, width, 2 * width, 4 * width, 4 * width];
        let cfg = Conv2dConfig {
            padding: 1,
            stride: 2,
            ..Default::default()
        };
        let conv = (0..4)
            .map(|i| conv2d(chans[i], chans[i + 1], 4, cfg, vb.pp("conv").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let proj = linear(4 * width * 4 * 4, out_dim, vb.pp("proj"))?;
        Ok(Self { conv, proj })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for conv in &self.conv {
            x = conv.forward(&x)?.relu()?;
        }
        self.proj.forward(&x.flatten_from(1)?)
    }
}

/// The PolicyNet with its goal encoder.
#[derive(Debug)]
pub struct PolicyNet {
    frame_encoder: ConvEncoder,
    goal_encoder: ConvEncoder,
    fc1: Linear,
    fc2: Linear,
    cfg: PolicyNetConfig,
}

/// uint8 `[B, 64, 64, 3]` → f32 `[B, 3, 64, 64]` in [0, 1].
fn to_input(frames: &Tensor) -> Result<Tensor> {
    frames.permute((0, 3, 1, 2))?.to_dtype(DType::F32)? / 255.0
}

impl PolicyNet {
    /// Builds the network from `vb` (paths as in the PyTorch module).
    pub fn load(vb: VarBuilder, cfg: &PolicyNetConfig) -> Result<Self> {
        Ok(Self {
            frame_encoder: ConvEncoder::load(vb.pp("frame_encoder"), 3, cfg.width, cfg.frame_dim)?,
            goal_encoder: ConvEncoder::load(vb.pp("goal_encoder"), 3, cfg.width, cfg.goal_dim)?,
            fc1: linear(
                cfg.frame_dim + cfg.goal_dim,
                cfg.hidden,
                vb.pp("head").pp("fc1"),
            )?,
            fc2: linear(cfg.hidden, NUM_ACTIONS, vb.pp("head").pp("fc2"))?,
            cfg: *cfg,
        })
    }

    /// Its sizes.
    pub fn config(&self) -> &PolicyNetConfig {
        &self.cfg
    }

    /// φ(goal frame) → `[B, goal_dim]`: made once per goal, used for every frame until the
    /// next, so it does not see the frame being acted on.
    pub fn embed_goal(&self, goal: &Tensor) -> Result<Tensor> {
        self.goal_encoder.forward(&to_input(goal)?)
    }

    /// Action logits `[B, 17]` for frames and goal embeddings (zeros: no goal).
    pub fn forward(&self, obs: &Tensor, goal: &Tensor) -> Result<Tensor> {
        self.head(&self.frame_encoder.forward(&to_input(obs)?)?, goal)
    }

    fn head(&self, features: &Tensor, goal: &Tensor) -> Result<Tensor> {
        let x = Tensor::cat(&[features.clone(), goal.clone()], 1)?;
        self.fc2.forward(&self.fc1.forward(&x)?.relu()?)
    }

    /// Classifier-free guidance: uncond + scale · (cond − uncond). The frame is encoded once;
    /// only the small head runs twice, so guidance costs little per frame.
    pub fn guided(&self, obs: &Tensor, goal: &Tensor, scale: f64) -> Result<Tensor> {
        let features = self.frame_encoder.forward(&to_input(obs)?)?;
        let cond = self.head(&features, goal)?;
        if scale == 1.0 {
            return Ok(cond);
        }
        let uncond = self.head(&features, &goal.zeros_like()?)?;
        (&uncond + ((cond - &uncond)? * scale)?)?.contiguous()
    }
}

impl PolicyNet {
    /// Opens the checkpoint at `path` (config from the `.json` beside it), refusing a bad one.
    pub fn open(path: &std::path::Path) -> std::result::Result<Self, crate::WeightsError> {
        let ckpt = crate::Checkpoint::open(path)?;
        let cfg: PolicyNetConfig = ckpt.config()?;
        Self::load(ckpt.var_builder(), &cfg).map_err(|e| ckpt.model_error(e))
    }
}
