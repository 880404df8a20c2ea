//! How each payload's service is named and sized.
//!
//! Every process opens a service with the constants of its payload type, so the settings can
//! never disagree between processes. The service is opened as `coi/<SERVICE>` (e.g. `coi/frame`)
//! in the deployment's iceoryx2 prefix `coi_<deployment>_`, together with an event service of the
//! same name; `docs/payloads.md` lists every service with its settings for foreign clients.
//!
//! Sizes are what the deployment needs plus room for two outside observers per service, no
//! more: each publisher reserves `max_subscribers × (buffer + 2 borrowed) + history + 2 loaned`
//! payloads of shared memory, so memory grows with `max_subscribers × buffer` (for `coi/frame`,
//! 6 × (32 + 2) + 2 = 206 frames, about 2.5 MB per publisher). Frames, world states and actions
//! get a buffer of 32: the supervisor reads them in batches, every few milliseconds, rather than
//! being woken by each (a wake-up of its CPU per frame costs the acting pair).

use core::fmt::Debug;

use iceoryx2::prelude::*;

use crate::payload::{
    Action, Frame, Goal, Imagination, Instruction, OracleFrame, Status, Tick, WorldState,
};

/// A payload type with its service name and sizing.
pub trait Topic: Debug + ZeroCopySend + PlacementDefault + 'static {
    /// Service name within the deployment; opened as `coi/<SERVICE>`.
    const SERVICE: &'static str;
    /// Samples a late subscriber receives on connecting.
    const HISTORY: usize = 0;
    /// Largest receive buffer a subscriber may ask for; the oldest sample is overwritten.
    const MAX_BUFFER: usize = 2;
    /// Publishers at once (a restarted process may overlap its dead predecessor until the
    /// dead node is cleaned up).
    const MAX_PUBLISHERS: usize = 2;
    /// Subscribers at once, and listeners on the paired event service. The most any service has
    /// in a deployment is 3 (`frame`: policy-proc, imaginator-proc, coi; `instruction`:
    /// env-bridge, policy-proc, imaginator-proc); one more for a restarted process whose
    /// SIGKILLed predecessor still holds its slot until the dead node is reaped; and two for
    /// outside observers (a foreign client, a probe).
    const MAX_SUBSCRIBERS: usize = 6;
    /// Whether a send notifies the event service. False for a payload that always goes out
    /// just before another one that does (a world state, an oracle frame: before their frame),
    /// so receivers read it when that one wakes them; waking them twice per frame costs a
    /// syscall per listener and a wake-up per frame on the acting path.
    const WAKES: bool = true;
}

/// The event service (`coi/frame_due`, sized as `coi/frame`'s, no samples of its own) on which
/// env-bridge wakes an imaginator-proc for the frames it is due to imagine from
/// ([`crate::config::EnvBridgeConfig::frame_due_every`]). A fast imaginator then sleeps through
/// the frames between, each of which would wake its idle CPU: a cost the acting pair pays.
pub const FRAME_DUE: &str = "frame_due";

impl Topic for Frame {
    const SERVICE: &'static str = "frame";
    const MAX_BUFFER: usize = 32;
}

impl Topic for WorldState {
    const SERVICE: &'static str = "world_state";
    const MAX_BUFFER: usize = 32;
    const WAKES: bool = false;
}

impl Topic for Instruction {
    const SERVICE: &'static str = "instruction";
    const HISTORY: usize = 1;
    const MAX_BUFFER: usize = 4;
}

impl Topic for Imagination {
    const SERVICE: &'static str = "imagination";
    const HISTORY: usize = 1;
}

impl Topic for Goal {
    const SERVICE: &'static str = "goal";
    const HISTORY: usize = 1;
}

impl Topic for OracleFrame {
    const SERVICE: &'static str = "oracle";
    const HISTORY: usize = 1;
    const WAKES: bool = false;
}

impl Topic for Action {
    const SERVICE: &'static str = "action";
    const MAX_BUFFER: usize = 32;
}

impl Topic for Status {
    const SERVICE: &'static str = "status";
    const MAX_BUFFER: usize = 16;
    const MAX_PUBLISHERS: usize = 8;
}

impl Topic for Tick {
    const SERVICE: &'static str = "tick";
    const MAX_BUFFER: usize = 8;
}
