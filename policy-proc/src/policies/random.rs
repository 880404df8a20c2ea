//! Uniformly random actions (a baseline).

use coi_protocol::payload::{ActionSource, NUM_ACTIONS};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

use crate::policy::{Decision, Observation, Policy, PolicyError};

/// Picks each action uniformly at random from a seeded generator.
#[derive(Debug)]
pub struct RandomPolicy {
    rng: SmallRng,
}

impl RandomPolicy {
    /// A random policy with a fixed seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: SmallRng::seed_from_u64(seed),
        }
    }
}

impl Policy for RandomPolicy {
    fn source(&self) -> ActionSource {
        ActionSource::Random
    }

    fn act(&mut self, _obs: &Observation<'_>) -> Result<Decision, PolicyError> {
        Ok(Decision::action(self.rng.random_range(0..NUM_ACTIONS) as u8))
    }
}
