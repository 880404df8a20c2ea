//! `coi`: the Imaginator (discrete diffusion over tile tokens) and its Goal Generator.
//!
//! frame → tile tokens + lighting → imagined world tokens, displacement and inventory →
//! the imagined frame, lit as the current one → φ → goal, through the learned Goal Generator
//! (φ(imagination), φ(frame), instruction → goal) or the identity path (φ(imagination) as it
//! is), whichever `goal_generator.json` chose on the validation split.

use std::path::Path;

use candle_core::{Device, Tensor};
use coi_models::tiles::WORLD_TILES;
use coi_models::{
    Decoding, GoalGenerator, Imaginator, PolicyNet, TEXT_DIM, TextConditioning, TextEncoder,
    Tokenizer, WeightsError,
};
use coi_protocol::config::GoalPath;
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

/// The goal path `goal_generator.json` chose (`chosen`: validation, then closed loop); the identity
/// path where the weights folder has no Goal Generator.
pub fn chosen_goal_path(weights: &Path) -> Result<GoalPath, WeightsError> {
    let path = weights.join("goal_generator.json");
    if !path.exists() {
        return Ok(GoalPath::Identity);
    }
    match card(&path)?["chosen"].as_str() {
        Some("identity") => Ok(GoalPath::Identity),
        Some(s) if s.starts_with("cvae") => Ok(GoalPath::Cvae),
        other => Err(WeightsError::Format {
            path,
            detail: format!("`chosen` is {other:?}, not identity or cvae-*"),
        }),
    }
}

/// The `coi` producer.
#[derive(Debug)]
pub struct CoiProducer {
    tokenizer: Tokenizer,
    imaginator: Imaginator,
    text: TextEncoder,
    policy: PolicyNet,
    generator: Option<GoalGenerator>,
    decoding: Decoding,
    horizon: usize,
}

impl CoiProducer {
    /// Opens MiniLM in `minilm` and, in `weights`, the tokenizer, the Imaginator, the
    /// PolicyNet (for φ) and, on the `Cvae` path, the Goal Generator. It imagines `every` steps
    /// ahead, clamped to the horizons it was trained on (the card's `horizons`).
    pub fn open(
        minilm: &Path,
        weights: &Path,
        decoding: Option<Decoding>,
        every: u64,
        path: GoalPath,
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
        if imaginator.config().text_dim != TEXT_DIM {
            return Err(WeightsError::Model {
                path: weights.join("imaginator.safetensors"),
                detail: format!(
                    "reads texts of {}, MiniLM's have {TEXT_DIM}",
                    imaginator.config().text_dim
                ),
            });
        }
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
        let policy = PolicyNet::open(&weights.join("policy_net.safetensors"))?;
        let generator = match path {
            GoalPath::Identity => None,
            GoalPath::Cvae => {
                let file = weights.join("goal_generator.safetensors");
                let g = GoalGenerator::open(&file)?;
                let c = g.config();
                if c.goal_dim() != policy.config().goal_dim() || c.text_dim != TEXT_DIM {
                    return Err(WeightsError::Model {
                        path: file,
                        detail: format!(
                            "made for goals of {} and texts of {}, the PolicyNet's goals have {}",
                            c.goal_dim(),
                            c.text_dim,
                            policy.config().goal_dim()
                        ),
                    });
                }
                Some(g)
            }
        };
        Ok(Self {
            tokenizer,
            imaginator,
            text: TextEncoder::open(minilm)?,
            policy,
            generator,
            decoding,
            horizon,
        })
    }

    /// The goal path in use.
    pub fn goal_path(&self) -> GoalPath {
        match self.generator {
            Some(_) => GoalPath::Cvae,
            None => GoalPath::Identity,
        }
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
        let text = match self.imaginator.config().text_conditioning {
            TextConditioning::Sentence => self.text.embed(instruction),
            TextConditioning::GoalQueries => self.text.states(instruction),
        }
        .map_err(failed)?;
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

    fn embed(&self, pixels: &[u8]) -> Result<Vec<f32>, ProduceError> {
        embed_frame(&self.policy, pixels)
    }

    fn goal_of(
        &self,
        pixels: &[u8],
        instruction: &str,
        imagined: &[u8],
    ) -> Result<Vec<f32>, ProduceError> {
        let phi = self.embed(imagined)?;
        let Some(generator) = &self.generator else {
            return Ok(phi);
        };
        let failed = |e: candle_core::Error| ProduceError(e.to_string());
        let row = |v: Vec<f32>| {
            let n = v.len();
            Tensor::from_vec(v, (1, n), &Device::Cpu).map_err(failed)
        };
        let frame = row(self.embed(pixels)?)?;
        let text = row(self.text.embed(instruction).map_err(failed)?)?;
        generator
            .forward(&row(phi)?, &frame, &text)
            .and_then(|g| g.squeeze(0))
            .and_then(|g| g.to_vec1::<f32>())
            .map_err(failed)
    }
}
