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
