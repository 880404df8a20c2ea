//! Perturbation for data collection: bursts of random actions replace the wrapped policy's
//! choice on a configurable share of steps, so that a policy cloned from the data also sees
//! the states it must recover from (the wrapped expert replans from wherever it lands).

use coi_protocol::payload::{ActionSource, NUM_ACTIONS};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

use crate::policy::{Decision, Observation, Policy, PolicyError};

/// Longest burst of perturbed steps; bursts are 1..=MAX_BURST long, uniformly.
const MAX_BURST: u32 = 4;

/// Wraps a policy and perturbs about `share` of its steps.
pub struct Perturbed {
    inner: Box<dyn Policy>,
    start_probability: f64,
    rng: SmallRng,
    burst_left: u32,
}

impl std::fmt::Debug for Perturbed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Perturbed")
            .field("start_probability", &self.start_probability)
            .field("burst_left", &self.burst_left)
            .finish_non_exhaustive()
    }
}

impl Perturbed {
    /// Perturbs about `share` (0..1) of the steps of `inner`, seeded.
    pub fn new(inner: Box<dyn Policy>, share: f64, seed: u64) -> Self {
        let share = share.clamp(0.0, 0.95);
        let mean_burst = f64::from(1 + MAX_BURST) / 2.0;
        // A burst starts on an unperturbed step with probability p and lasts mean_burst
        // steps on average, so the perturbed share is p·b / (1 − p + p·b); solve for p.
        let start_probability = share / (mean_burst - share * (mean_burst - 1.0));
        Self {
            inner,
            start_probability,
            rng: SmallRng::seed_from_u64(seed),
            burst_left: 0,
        }
    }
}

impl Policy for Perturbed {
    fn source(&self) -> ActionSource {
        self.inner.source()
    }

    fn needs_world_state(&self) -> bool {
        self.inner.needs_world_state()
    }

    fn begin_episode(&mut self, episode: u64) {
        self.burst_left = 0;
        self.inner.begin_episode(episode);
    }

    fn act(&mut self, obs: &Observation<'_>) -> Result<Decision, PolicyError> {
        if self.burst_left == 0 && self.rng.random_bool(self.start_probability) {
            self.burst_left = self.rng.random_range(1..=MAX_BURST);
        }
        if self.burst_left > 0 {
            self.burst_left -= 1;
            // The wrapped policy still sees the frame (the expert keeps its instruction).
            let _ = self.inner.act(obs)?;
            return Ok(Decision {
                action: self.rng.random_range(0..NUM_ACTIONS) as u8,
                logits: None,
                perturbed: true,
            });
        }
        self.inner.act(obs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policies::RandomPolicy;
    use coi_protocol::payload::Frame;

    #[test]
    fn perturbs_about_the_requested_share() {
        // SAFETY: plain old data.
        let frame: Frame = unsafe { std::mem::zeroed() };
        for share in [0.0, 0.1, 0.3] {
            let mut p = Perturbed::new(Box::new(RandomPolicy::new(1)), share, 7);
            let obs = Observation {
                frame: &frame,
                world: None,
                goal: None,
                instruction: None,
            };
            let n = 20_000;
            let perturbed = (0..n)
                .filter(|_| p.act(&obs).expect("act").perturbed)
                .count();
            let measured = perturbed as f64 / n as f64;
            assert!(
                (measured - share).abs() < 0.02,
                "share {share}: measured {measured}"
            );
        }
    }
}
