//! The text-prior baseline (STEVE-1 text): the decoder of a CVAE from the instruction's
//! MiniLM embedding to a goal embedding, with z = 0. Mirrors
//! `training/coi_training/train_text_prior.py` (`decoder.fc.{0,1,2}`).

use candle_core::{Module, Result, Tensor};
use candle_nn::{Linear, VarBuilder, linear};
use serde::{Deserialize, Serialize};

/// Sizes of the prior.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TextPriorConfig {
    /// Text embedding size (MiniLM: 384).
    pub text_dim: usize,
    /// Goal embedding size (the PolicyNet's).
    pub goal_dim: usize,
    /// CVAE latent size.
    pub latent_dim: usize,
    /// Hidden size.
    pub hidden: usize,
}

/// The decoder, run with z = 0.
#[derive(Debug)]
pub struct TextPrior {
    fc: Vec<Linear>,
    cfg: TextPriorConfig,
}

impl TextPrior {
    /// Builds the decoder from `vb`.
    pub fn load(vb: VarBuilder, cfg: &TextPriorConfig) -> Result<Self> {
        let dims = [
            cfg.text_dim + cfg.latent_dim,
            cfg.hidden,
            cfg.hidden,
            cfg.goal_dim,
        ];
        let fc = (0..3)
            .map(|i| linear(dims[i], dims[i + 1], vb.pp("decoder").pp("fc").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { fc, cfg: *cfg })
    }

    /// Opens the checkpoint at `path` (config from the `.json` beside it).
    pub fn open(path: &std::path::Path) -> std::result::Result<Self, crate::WeightsError> {
        let ckpt = crate::Checkpoint::open(path)?;
        let cfg: TextPriorConfig = ckpt.config()?;
        Self::load(ckpt.var_builder(), &cfg).map_err(|e| ckpt.model_error(e))
    }

    /// Goal embeddings `[B, goal_dim]` for text embeddings `[B, text_dim]`.
    pub fn forward(&self, text: &Tensor) -> Result<Tensor> {
        let z = Tensor::zeros(
            (text.dim(0)?, self.cfg.latent_dim),
            text.dtype(),
            text.device(),
        )?;
        let mut x = Tensor::cat(&[text.clone(), z], 1)?;
        for (i, fc) in self.fc.iter().enumerate() {
            x = fc.forward(&x)?;
            if i + 1 < self.fc.len() {
                x = x.relu()?;
            }
        }
        Ok(x)
    }
}
