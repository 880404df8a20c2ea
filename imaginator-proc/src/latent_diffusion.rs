//! `latent-diffusion`: the paper's Imaginator design (a VAE + a latent UNet, InstructPix2Pix
//! conditioning) as the reference row, with the same identity Goal Generator as `coi`.
//!
//! frame → lighting estimate and the unlit frame (tile tokenizer) → DDIM in latent space →
//! the imagined unlit frame, lit as the current one → φ → goal.

use std::path::Path;

use coi_models::latent_diffusion::noise_tensor;
use coi_models::tiles::light_world;
use coi_models::{LatentDiffusion, PolicyNet, Sampling, TextEncoder, Tokenizer, WeightsError};
use coi_protocol::payload::{FRAME_BYTES, GoalProducer};
use rand::{SeedableRng, rngs::SmallRng};

use crate::baselines::{embed_frame, standard_normal};
use crate::coi::{card, card_horizons};
use crate::producer::{FrameImaginator, ProduceError};

/// The sampling `latent_diffusion.json` selected on the validation split (`sampling`).
pub fn card_sampling(path: &Path) -> Result<Sampling, WeightsError> {
    serde_json::from_value(card(path)?["sampling"].clone()).map_err(|e| WeightsError::Format {
        path: path.to_path_buf(),
        detail: format!("no `sampling` chosen on validation: {e}"),
    })
}

/// The `latent-diffusion` producer.
#[derive(Debug)]
pub struct LatentDiffusionProducer {
    tokenizer: Tokenizer,
    model: LatentDiffusion,
    text: TextEncoder,
    policy: PolicyNet,
    sampling: Sampling,
    horizon: usize,
    rng: SmallRng,
}

impl LatentDiffusionProducer {
    /// Opens MiniLM in `minilm` and, in `weights`, the tokenizer (lighting), the model and the
    /// PolicyNet (for φ). It imagines `every` steps ahead, clamped to the trained horizons;
    /// the starting noise of each imagination comes from `seed`.
    pub fn open(
        minilm: &Path,
        weights: &Path,
        sampling: Option<Sampling>,
        every: u64,
        seed: u64,
    ) -> Result<Self, WeightsError> {
        let card = weights.join("latent_diffusion.json");
        let sampling = match sampling {
            Some(s) => s,
            None => card_sampling(&card)?,
        };
        let (k_min, k_max) = card_horizons(&card)?;
        Ok(Self {
            tokenizer: Tokenizer::open(&weights.join("tiles.safetensors"))?,
            model: LatentDiffusion::open(&weights.join("latent_diffusion.safetensors"))?,
            text: TextEncoder::open(minilm)?,
            policy: PolicyNet::open(&weights.join("policy_net.safetensors"))?,
            sampling,
            horizon: (every as usize).clamp(k_min, k_max),
            rng: SmallRng::seed_from_u64(seed),
        })
    }

    /// The sampling in use.
    pub fn sampling(&self) -> Sampling {
        self.sampling
    }
}

impl FrameImaginator for LatentDiffusionProducer {
    fn kind(&self) -> GoalProducer {
        GoalProducer::LatentDiffusion
    }

    fn imagine_frame(
        &mut self,
        pixels: &[u8],
        instruction: &str,
        out: &mut [u8],
    ) -> Result<(), ProduceError> {
        let failed = |e: candle_core::Error| ProduceError(e.to_string());
        let (tokens, lighting) = self.tokenizer.encode(pixels);
        let mut unlit = vec![0u8; FRAME_BYTES];
        self.tokenizer
            .decode(&tokens, coi_models::Lighting::UNLIT, &mut unlit);
        let text = self.text.embed(instruction).map_err(failed)?;
        let rng = &mut self.rng;
        let noise = noise_tensor(self.model.config(), || standard_normal(rng)).map_err(failed)?;
        let imagined = self
            .model
            .imagine(&unlit, &text, self.horizon, self.sampling, &noise)
            .map_err(failed)?;
        out.copy_from_slice(&imagined);
        light_world(out, lighting);
        Ok(())
    }

    /// The identity path: the Goal Generator was trained on `coi`'s imaginations, not these.
    fn goal_of(&self, _: &[u8], _: &str, imagined: &[u8]) -> Result<Vec<f32>, ProduceError> {
        self.embed(imagined)
    }

    fn embed(&self, pixels: &[u8]) -> Result<Vec<f32>, ProduceError> {
        embed_frame(&self.policy, pixels)
    }
}
