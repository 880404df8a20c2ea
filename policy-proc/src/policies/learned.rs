//! The learned PolicyNet (candle) acting on every frame toward the newest goal embedding.

use std::path::Path;

use candle_core::{Device, Tensor};
use coi_models::{PolicyNet, WeightsError};
use coi_protocol::config::{PolicyPlugin, PolicyProcConfig};
use coi_protocol::payload::{ActionSource, Goal, NUM_ACTIONS};
use rand::{Rng, SeedableRng, rngs::SmallRng};

use crate::policy::{Decision, Observation, Policy, PolicyError};

/// Settings of the learned policy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LearnedConfig {
    /// Classifier-free guidance scale (1: the plain conditional policy).
    pub guidance: f64,
    /// Take the most likely action instead of sampling.
    pub greedy: bool,
    /// Seed of the sampling.
    pub seed: u64,
}

/// PolicyNet over frame + goal embedding; no goal (or a zero-size one) acts unconditionally.
#[derive(Debug)]
pub struct Learned {
    net: PolicyNet,
    cfg: LearnedConfig,
    rng: SmallRng,
}

impl Learned {
    /// Opens the weights at `path`; a bad file is refused (the process must not start).
    pub fn open(path: &Path, cfg: LearnedConfig) -> Result<Self, WeightsError> {
        Ok(Self {
            net: PolicyNet::open(path)?,
            cfg,
            rng: SmallRng::seed_from_u64(cfg.seed),
        })
    }

    /// The PolicyNet that policy-proc's `config` names; `None` if it names another plugin.
    pub fn from_config(config: &PolicyProcConfig) -> Result<Option<Self>, WeightsError> {
        let PolicyPlugin::PolicyNet {
            weights,
            guidance,
            greedy,
        } = &config.policy
        else {
            return Ok(None);
        };
        let cfg = LearnedConfig {
            guidance: *guidance,
            greedy: *greedy,
            seed: config.seed,
        };
        Self::open(weights, cfg).map(Some)
    }

    /// A fixed goal of this network's length, for benchmarks: the work of a pass does not
    /// depend on what the goal says.
    pub fn bench_goal(&self) -> Box<Goal> {
        // SAFETY: Goal is plain old data: all-zero bytes are valid.
        let mut goal: Box<Goal> = unsafe { Box::new(std::mem::zeroed()) };
        goal.dim = self.goal_dim() as u32;
        for (i, v) in goal.embedding.iter_mut().enumerate() {
            *v = ((i * 37 % 101) as f32 - 50.0) / 50.0;
        }
        goal
    }

    /// Length of the goal embedding this network reads.
    pub fn goal_dim(&self) -> usize {
        self.net.config().goal_dim()
    }

    fn logits(&self, obs: &Observation<'_>) -> candle_core::Result<Vec<f32>> {
        let dim = self.net.config().goal_dim();
        let frame = Tensor::from_slice(&obs.frame.pixels[..], (1, 64, 64, 3), &Device::Cpu)?;
        let goal = match obs.goal.map(|g| g.embedding()) {
            Some(e) if e.len() == dim => Tensor::from_slice(e, (1, dim), &Device::Cpu)?,
            Some([]) | None => Tensor::zeros((1, dim), candle_core::DType::F32, &Device::Cpu)?,
            Some(e) => {
                candle_core::bail!("a goal of {} values; this PolicyNet takes {dim}", e.len())
            }
        };
        let logits = self.net.guided(&frame, &goal, self.cfg.guidance)?;
        logits.squeeze(0)?.to_vec1::<f32>()
    }
}

impl Policy for Learned {
    fn source(&self) -> ActionSource {
        ActionSource::Learned
    }

    fn act(&mut self, obs: &Observation<'_>) -> Result<Decision, PolicyError> {
        let logits = self
            .logits(obs)
            .map_err(|e| PolicyError::Failed(e.to_string()))?;
        let action = if self.cfg.greedy {
            argmax(&logits)
        } else {
            sample(&logits, self.rng.random::<f32>())
        };
        let mut out = [0f32; NUM_ACTIONS];
        out.copy_from_slice(&logits[..NUM_ACTIONS]);
        Ok(Decision {
            action: action as u8,
            logits: Some(out),
            perturbed: false,
        })
    }
}

fn argmax(logits: &[f32]) -> usize {
    logits
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i)
}

/// Index drawn from softmax(logits) with the uniform number `u` in [0, 1).
fn sample(logits: &[f32], u: f32) -> usize {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let weights: Vec<f32> = logits.iter().map(|l| (l - max).exp()).collect();
    let total: f32 = weights.iter().sum();
    let mut acc = 0.0;
    for (i, w) in weights.iter().enumerate() {
        acc += w / total;
        if u < acc {
            return i;
        }
    }
    logits.len() - 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_follows_the_softmax() {
        let logits = [0.0, (3.0f32).ln(), f32::NEG_INFINITY];
        // softmax = [0.25, 0.75, 0]
        assert_eq!(sample(&logits, 0.1), 0);
        assert_eq!(sample(&logits, 0.3), 1);
        assert_eq!(sample(&logits, 0.999), 1);
        assert_eq!(argmax(&logits), 1);
    }
}
