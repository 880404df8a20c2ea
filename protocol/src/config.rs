//! Settings that the supervisor writes and a process reads, typed once for both sides, so
//! the `coi` binary can build them without linking the process that runs them (env-bridge
//! links Python, policy-proc links candle).

use serde::{Deserialize, Serialize};

/// Who draws env-bridge's frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Render {
    /// env-bridge's Rust renderer, from the world's state (bit-identical to Crafter's, faster).
    #[default]
    Rust,
    /// Crafter's own `Env.render` (numpy and Pillow), for comparison.
    Crafter,
}

/// When and how far env-bridge's privileged oracle looks ahead (the expert's frame
/// `horizon` steps later, on a fork of the world).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct OracleConfig {
    /// Make an oracle frame on every step that is a multiple of this.
    pub every: u64,
    /// Expert steps on the copy.
    pub horizon: u64,
}

/// The guidance scale of policy-proc's committed PolicyNet: 1, one pass per frame. Its weights
/// are the guided policy (scale 2) distilled into the plain one, chosen on the validation split
/// and on training seeds (see `models/weights/policy_net.md`); a larger scale still works.
pub const DEFAULT_GUIDANCE: f64 = 1.0;

/// How imaginator-proc's `coi` producer turns an imagination into the goal the PolicyNet
/// follows (`--goal-generator`; by default what `goal_generator.json` chose: on validation,
/// then in closed loop on training seeds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GoalPath {
    /// φ(imagination) as it is (the PolicyNet's own goal encoder on the imagined frame).
    Identity,
    /// The learned Goal Generator: a CVAE decoder at z = 0 from φ(imagination), φ(frame) and
    /// the instruction.
    Cvae,
}

impl GoalPath {
    /// Its name on command lines and in task files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Identity => "identity",
            Self::Cvae => "cvae",
        }
    }
}

impl std::str::FromStr for GoalPath {
    type Err = String;

    fn from_str(name: &str) -> Result<Self, String> {
        [Self::Identity, Self::Cvae]
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| format!("no goal path {name:?}; identity or cvae"))
    }
}
