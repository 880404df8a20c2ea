//! How the env waits for actions.

use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Pacing of the env loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "kebab-case")]
pub enum Pacing {
    /// Each frame waits for its action up to `deadline_ms`, then applies noop and counts a miss.
    Lockstep {
        /// Deadline per frame in milliseconds.
        deadline_ms: u64,
    },
    /// Frames at a fixed rate; the env never waits and applies the newest action that arrived
    /// since the previous frame (noop and a miss if none did).
    RealTime {
        /// Frames per second.
        fps: f64,
    },
}

impl Default for Pacing {
    fn default() -> Self {
        Pacing::Lockstep { deadline_ms: 250 }
    }
}

impl Pacing {
    /// Time between frames in real-time mode.
    pub fn period(&self) -> Option<Duration> {
        match self {
            Pacing::RealTime { fps } if *fps > 0.0 => Some(Duration::from_secs_f64(1.0 / fps)),
            _ => None,
        }
    }
}
