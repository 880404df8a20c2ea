//! The scripted expert (`coi_expert`) as a policy plugin: it reads the privileged world state.

use coi_expert::Expert;
use coi_protocol::payload::ActionSource;

use crate::policy::{Decision, Observation, Policy, PolicyError};

impl Policy for Expert {
    fn source(&self) -> ActionSource {
        ActionSource::Expert
    }

    fn needs_world_state(&self) -> bool {
        true
    }

    fn begin_episode(&mut self, _episode: u64) {
        Expert::begin_episode(self);
    }

    fn act(&mut self, obs: &Observation<'_>) -> Result<Decision, PolicyError> {
        let world = obs.world.ok_or(PolicyError::NoWorldState {
            episode: obs.frame.episode,
            step: obs.frame.step,
        })?;
        self.follow(obs.instruction, world);
        Ok(Decision::action(self.decide(world)))
    }
}
