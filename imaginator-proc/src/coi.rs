//! `coi`: the Imaginator (discrete diffusion over tile tokens) and the identity Goal Generator
//! (the PolicyNet's own goal encoder φ on the imagined frame).
//!
//! frame → tile tokens + lighting → imagined world tokens, displacement and inventory →
//! the imagined frame, lit as the current one → φ → goal.

use std::path::Path;

use coi_models::tiles::WORLD_TILES;
use coi_models::{Decoding, Imaginator, PolicyNet, TextEncoder, Tokenizer, WeightsError};
use coi_protocol::payload::GoalProducer;

use crate::baselines::embed_frame;
use crate::producer::{FrameImaginator, ProduceError};

/// A model card (`*.json` beside the weights), refused as a bad weights file when unreadable.
pub(crate) fn card(path: &Path) -> Result<serde_json::Value, WeightsError> {
    let bytes = std::fs::read(path).map_err(|source| WeightsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|e| WeightsError::Format {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// The horizons (steps ahead) of the Goal Drift triplets the Imaginator was trained on.
pub fn card_horizons(path: &Path) -> Result<(usize, usize), WeightsError> {
    let v = card(path)?;
    let h = &v["horizons"];
    match (h[0].as_u64(), h[1].as_u64()) {
        (Some(a), Some(b)) if a <= b => Ok((a as usize, b as usize)),
        _ => Err(WeightsError::Format {
            path: path.to_path_buf(),
            detail: "no `horizons` [k_min, k_max]".into(),
        }),
    }
}

/// The decoding `imaginator.json` selected on the validation split (`decoding`), or 4 rounds
/// unguided when the card has none.
pub fn card_decoding(path: &Path) -> Result<Decoding, WeightsError> {
    let v = card(path)?;
    let d = &v["decoding"];
    Ok(Decoding {
        steps: d["steps"].as_u64().unwrap_or(4) as usize,
        text_scale: d["text_scale"].as_f64().unwrap_or(1.0) as f32,
        image_scale: d["image_scale"].as_f64().unwrap_or(1.0) as f32,
        change_threshold: d["change_threshold"].as_f64().map(|t| t as f32),
    })
}

/// The `coi` producer.
#[derive(Debug)]
pub struct CoiProducer {
    tokenizer: Tokenizer,
    imaginator: Imaginator,
    text: TextEncoder,
    policy: PolicyNet,
    decoding: Decoding,
    horizon: usize,
}

impl CoiProducer {
    /// Opens MiniLM in `minilm` and, in `weights`, the tokenizer, the Imaginator and the
    /// PolicyNet (for φ). It imagines `every` steps ahead, clamped to the horizons it was
    /// trained on (the card's `horizons`).
    pub fn open(
        minilm: &Path,
        weights: &Path,
        decoding: Option<Decoding>,
        every: u64,
    ) -> Result<Self, WeightsError> {
        let card = weights.join("imaginator.json");
        let decoding = match decoding {
            Some(d) => d,
            None => card_decoding(&card)?,
        };
        let (k_min, k_max) = card_horizons(&card)?;
        let horizon = (every as usize).clamp(k_min, k_max);
        let tokenizer = Tokenizer::open(&weights.join("tiles.safetensors"))?;
        let imaginator = Imaginator::open(&weights.join("imaginator.safetensors"))?;
        if imaginator.config().codes != tokenizer.size() {
            return Err(WeightsError::Model {
                path: weights.join("imaginator.safetensors"),
                detail: format!(
                    "trained on {} codes, tiles.safetensors has {}",
                    imaginator.config().codes,
                    tokenizer.size()
                ),
            });
        }
        Ok(Self {
            tokenizer,
            imaginator,
            text: TextEncoder::open(minilm)?,
            policy: PolicyNet::open(&weights.join("policy_net.safetensors"))?,
            decoding,
            horizon,
        })
    }
}

impl FrameImaginator for CoiProducer {
    fn kind(&self) -> GoalProducer {
        GoalProducer::Imaginator
    }

    fn imagine_frame(
        &mut self,
        pixels: &[u8],
        instruction: &str,
        out: &mut [u8],
    ) -> Result<(), ProduceError> {
        let failed = |e: candle_core::Error| ProduceError(e.to_string());
        let (mut tokens, lighting) = self.tokenizer.encode(pixels);
        let text = self.text.embed(instruction).map_err(failed)?;
        let im = self
            .imaginator
            .imagine(
                &tokens,
                &text,
                self.horizon,
                self.decoding,
                &self.tokenizer.read_inventory(&tokens),
            )
            .map_err(failed)?;
        tokens[..WORLD_TILES].copy_from_slice(&im.world);
        self.tokenizer.draw_inventory(&mut tokens, &im.inventory);
        self.tokenizer.decode(&tokens, lighting, out);
        Ok(())
    }

    fn goal_of(&self, imagined: &[u8]) -> Result<Vec<f32>, ProduceError> {
        embed_frame(&self.policy, imagined)
    }
}
