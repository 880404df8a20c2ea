//! env-bridge: real Crafter behind iceoryx2.
//!
//! Each step draws the frame in Rust (`render`, pixel-identical to Crafter's own render, which
//! stays behind the config's `render`) straight into a loaned `Frame` sample, publishes it with
//! the privileged `WorldState`, takes the policy's `Action` (lockstep: wait up to a deadline,
//! else noop; real-time: never wait) and records the episode to disk.

pub mod bridge;
pub mod crafter;
pub mod oracle;
pub mod render;

pub use bridge::{BridgePorts, RunSummary, run};
pub use crafter::{Crafter, CrafterError, StepOutcome};
