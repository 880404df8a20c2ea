//! The policy plugin interface.

use coi_protocol::payload::{ActionSource, Frame, Goal, NUM_ACTIONS, WorldState};

/// What a policy sees for one frame.
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// The frame to act on.
    pub frame: &'a Frame,
    /// Privileged state of the same step, only for policies that declare
    /// [`Policy::needs_world_state`] (the scripted expert).
    pub world: Option<&'a WorldState>,
    /// The newest goal, if any producer has published one.
    pub goal: Option<&'a Goal>,
    /// The instruction in force (id, text), if any.
    pub instruction: Option<(u32, &'a str)>,
}

/// A policy's choice for one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Crafter action index, `0..17`.
    pub action: u8,
    /// Action logits, for policies that have them (a learned policy with classifier-free
    /// guidance reports the guided logits).
    pub logits: Option<[f32; NUM_ACTIONS]>,
    /// The action replaces the policy's choice on purpose (see `policies::Perturbed`).
    pub perturbed: bool,
}

impl Decision {
    /// A decision without logits.
    pub fn action(action: u8) -> Self {
        Self {
            action,
            logits: None,
            perturbed: false,
        }
    }
}

/// Why a policy could not act.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The policy needs `WorldState` and none arrived for this frame.
    #[error("no world state for episode {episode} step {step}")]
    NoWorldState {
        /// Episode of the frame.
        episode: u64,
        /// Step of the frame.
        step: u64,
    },
    /// Inference failed.
    #[error("policy failed: {0}")]
    Failed(String),
}

/// A policy plugin: frame (+ goal embedding, + instruction) → action.
pub trait Policy: Send {
    /// What to put in `Action::source`.
    fn source(&self) -> ActionSource;

    /// Whether [`Observation::world`] must be filled (privileged policies only).
    fn needs_world_state(&self) -> bool {
        false
    }

    /// Called on every episode's first frame.
    fn begin_episode(&mut self, _episode: u64) {}

    /// Chooses the action for one frame.
    fn act(&mut self, obs: &Observation<'_>) -> Result<Decision, PolicyError>;
}
