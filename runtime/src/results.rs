//! Per-episode results (JSON; the pictures are `chain_view`'s).

use serde::{Deserialize, Serialize};

/// One instruction's stretch of an episode.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Segment {
    /// The instruction text.
    pub instruction: String,
    /// The task it maps to (`null` if none).
    pub task: Option<coi_world::Task>,
    /// First step under this instruction.
    pub start_step: u64,
    /// Last step seen under it.
    pub end_step: u64,
    /// Steps from the start to the first success, if it succeeded.
    pub steps_to_success: Option<u64>,
    /// Units gained during the segment: achievement counts, or for explore the largest
    /// distance in tiles from where the segment started.
    pub units: f64,
}

/// A restart the supervisor performed, and how fast the process was useful again.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Restart {
    /// Which process.
    pub process: String,
    /// Env step at which it was found dead.
    pub at_step: u64,
    /// Why it ended.
    pub status: String,
    /// Milliseconds from its restart to its first output (a goal or an action), if any.
    pub first_output_ms: Option<f64>,
}

/// Entries of [`EpisodeResult::goal_age_counts`].
pub const GOAL_AGE_BINS: usize = 320;

/// Counts of integer `values` per value, the last bin taking every value from `bins` − 1 up.
pub fn histogram(values: &[f64], bins: usize) -> Vec<u64> {
    let mut counts = vec![0; bins];
    for v in values {
        counts[(v.max(0.0) as usize).min(bins - 1)] += 1;
    }
    counts
}

/// Quantiles of one measured quantity over an episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// How many values.
    pub count: usize,
    /// Median.
    pub p50: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

impl Spread {
    /// The spread of `values`, `None` if there are none.
    pub fn of(mut values: Vec<f64>) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let n = values.len();
        let rank = |q: f64| values[((q * n as f64).ceil() as usize).clamp(1, n) - 1];
        Some(Self {
            count: n,
            p50: rank(0.5),
            p99: rank(0.99),
            max: values[n - 1],
        })
    }
}

/// Everything one episode produced.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode index.
    pub episode: u64,
    /// World seed.
    pub seed: u64,
    /// Frames the supervisor saw (it may skip some under load; the recording has all).
    pub frames_seen: u64,
    /// Last step.
    pub steps: u64,
    /// Frames whose action missed the lockstep deadline (noop applied).
    pub missed_actions: u64,
    /// Real-time runs: stalls of the machine during the episode, the times a watch thread
    /// (one per CPU) woke at least [`crate::stalls::THRESHOLD`] late, overlapping ones once;
    /// `None` in lockstep.
    #[serde(default)]
    pub machine_stalls: Option<u64>,
    /// Real-time runs: of `missed_actions`, those env-bridge reported in a status window
    /// (from its previous status to this one) that held a machine stall.
    #[serde(default)]
    pub missed_actions_in_stalls: Option<u64>,
    /// Actions the policy sent.
    pub actions: u64,
    /// Actions sent before the policy held any goal (acting never waits for the first one).
    pub actions_before_first_goal: u64,
    /// Actions sent without a goal after the policy had held one (it keeps its last goal, so
    /// this stays 0 even while the imaginator is down).
    pub actions_that_lost_their_goal: u64,
    /// Distinct goals the policy acted on.
    pub goals_acted_on: u64,
    /// Goals published during the episode (with an embedding).
    pub goals: u64,
    /// Goals published without an embedding (only the `delay` stand-in makes them).
    pub empty_goals: u64,
    /// The distinct sizes of the published goals' embeddings (the policy's `goal_dim`).
    pub goal_dims: std::collections::BTreeSet<u32>,
    /// The producers that made them, by name (`coi`, `oracle`, …).
    pub goal_producers: std::collections::BTreeSet<String>,
    /// The smallest L2 norm of a published goal embedding (0 would be "no goal").
    pub smallest_goal_norm: Option<f64>,
    /// Whether the player died.
    pub died: bool,
    /// Seconds from the first frame's render to the last frame's (the env loop's own clock).
    pub env_seconds: f64,
    /// Frames per second of the env loop over the episode (`steps / env_seconds`).
    pub env_fps: f64,
    /// Mean time policy-proc took from receiving a frame to sending its action, ms (the
    /// actions' `decide_ns`).
    #[serde(default)]
    pub decide_ms: f64,
    /// How old each action's goal was, in frames: the action's step − the step of the frame
    /// the goal was imagined from (what asynchrony, and a link, cost the policy).
    pub goal_age_frames: Option<Spread>,
    /// The same ages as a histogram: entry `a` counts the actions whose goal was `a` frames
    /// old, the last entry every age from [`GOAL_AGE_BINS`] − 1 up.
    #[serde(default)]
    pub goal_age_counts: Vec<u64>,
    /// From the render of a goal's source frame to the goal's arrival at the supervisor, ms (on
    /// this host's clock: imagining, plus the link's round trip when the imaginator is remote).
    pub goal_latency_ms: Option<Spread>,
    /// The instruction schedule as it played out.
    pub segments: Vec<Segment>,
    /// Restarts during the episode.
    pub restarts: Vec<Restart>,
    /// Refusals reported by the processes (e.g. invalid instructions).
    pub refusals: Vec<String>,
    /// File name of the strip image.
    pub strip: Option<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_histogram_counts_each_age_and_gathers_the_oldest_in_its_last_bin() {
        assert_eq!(histogram(&[0.0, 2.0, 2.0, 7.0, 30.0], 4), [1, 0, 2, 2]);
        assert_eq!(histogram(&[], 3), [0, 0, 0]);
    }

    #[test]
    fn a_spread_takes_nearest_ranks_and_is_none_without_values() {
        assert_eq!(Spread::of(Vec::new()), None);
        let one = Spread::of(vec![7.0]).expect("spread");
        assert_eq!((one.count, one.p50, one.p99, one.max), (1, 7.0, 7.0, 7.0));
        let two = Spread::of(vec![3.0, 1.0]).expect("spread");
        assert_eq!((two.p50, two.p99, two.max), (1.0, 3.0, 3.0));
        // 1..=100 in reverse: the median is the 50th value, the 99th percentile the 99th.
        let hundred = Spread::of((1..=100).rev().map(f64::from).collect()).expect("spread");
        assert_eq!((hundred.p50, hundred.p99, hundred.max), (50.0, 99.0, 100.0));
    }
}
