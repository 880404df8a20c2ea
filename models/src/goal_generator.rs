//! The Goal Generator: the decoder of the paper's CVAE from (imagination, current frame,
//! instruction) to the PolicyNet's goal, run with z = 0 (the prior's mean).
//!
//! Mirrors `training/coi_training/goal_generator.py` name for name: `text` (the instruction's
//! embedding → channels broadcast over the tile grid) and `decoder.conv.{i}` (3×3 convolutions
//! over [φ(imagination), φ(frame), text, z] → a correction added to φ(imagination)). Inputs and
//! output are flat goal maps (`goal_channels × 9 × 9`, channel-major, as in the `Goal` payload).
//! It runs once per imagination, so plain NCHW convolutions are fast enough.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Linear, VarBuilder, conv2d, linear};
use serde::{Deserialize, Serialize};

/// Sizes of the generator (`goal_generator.json`'s `config`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct GoalGeneratorConfig {
    /// Channels of a goal map (the PolicyNet's).
    pub goal_channels: usize,
    /// Side of the goal map (Crafter's 9 tiles).
    pub grid: usize,
    /// Sentence embedding size (MiniLM: 384).
    pub text_dim: usize,
    /// Channels the instruction is projected to.
    pub text_channels: usize,
    /// CVAE latent size (zeros at inference, still inputs of the first convolution).
    pub latent_dim: usize,
    /// Channels of the hidden convolutions.
    pub width: usize,
    /// Convolutions of the decoder.
    pub layers: usize,
}

impl GoalGeneratorConfig {
    /// Floats of a goal map.
    pub fn goal_dim(&self) -> usize {
        self.goal_channels * self.grid * self.grid
    }
}

/// The decoder.
#[derive(Debug)]
pub struct GoalGenerator {
    text: Linear,
    conv: Vec<Conv2d>,
    cfg: GoalGeneratorConfig,
}

impl GoalGenerator {
    /// Builds the decoder from `vb`.
    pub fn load(vb: VarBuilder, cfg: &GoalGeneratorConfig) -> Result<Self> {
        let text = linear(cfg.text_dim, cfg.text_channels, vb.pp("text"))?;
        let c_in = 2 * cfg.goal_channels + cfg.text_channels + cfg.latent_dim;
        let mut channels = vec![c_in];
        channels.extend(std::iter::repeat_n(cfg.width, cfg.layers.saturating_sub(1)));
        channels.push(cfg.goal_channels);
        let same = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        let conv = channels
            .windows(2)
            .enumerate()
            .map(|(i, io)| conv2d(io[0], io[1], 3, same, vb.pp("decoder").pp("conv").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            text,
            conv,
            cfg: *cfg,
        })
    }

    /// Opens the checkpoint at `path` (config from the `.json` beside it).
    pub fn open(path: &std::path::Path) -> std::result::Result<Self, crate::WeightsError> {
        let ckpt = crate::Checkpoint::open(path)?;
        let cfg: GoalGeneratorConfig = ckpt.config()?;
        Self::load(ckpt.var_builder(), &cfg).map_err(|e| ckpt.model_error(e))
    }

    /// The generator's sizes.
    pub fn config(&self) -> &GoalGeneratorConfig {
        &self.cfg
    }

    /// Goals `[B, goal_dim]` for φ(imagination) and φ(current frame) (`[B, goal_dim]` each) and
    /// the instruction's sentence embeddings `[B, text_dim]`.
    pub fn forward(&self, imagined: &Tensor, frame: &Tensor, text: &Tensor) -> Result<Tensor> {
        let c = &self.cfg;
        let b = imagined.dim(0)?;
        let map = |t: &Tensor| t.reshape((b, c.goal_channels, c.grid, c.grid));
        let broadcast = |t: &Tensor| {
            let n = t.dim(1)?;
            t.reshape((b, n, 1, 1))?
                .broadcast_as((b, n, c.grid, c.grid))
        };
        let text = broadcast(&self.text.forward(text)?)?;
        let z = Tensor::zeros(
            (b, c.latent_dim, c.grid, c.grid),
            imagined.dtype(),
            imagined.device(),
        )?;
        let mut x = Tensor::cat(&[map(imagined)?, map(frame)?, text, z], 1)?;
        for (i, conv) in self.conv.iter().enumerate() {
            x = conv.forward(&x)?;
            if i + 1 < self.conv.len() {
                x = x.relu()?;
            }
        }
        imagined + x.flatten_from(1)?
    }
}
