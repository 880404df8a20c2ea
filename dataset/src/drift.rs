//! Goal Drift Collection: the paper's Algorithm 1 (backward drift b times, forward drift once)
//! and the ablation variants of its Table 3, as indices into recorded episodes.
//!
//! # Crafter defaults: k ∈ [4, 8], b = 3
//! The paper drifts k ∈ [20, 25] frames at Minecraft's 20 fps: about one second, a few blocks
//! of walking, so the sub-goal is still near what the agent sees. In Crafter one step moves
//! one tile and the view is 9×7 tiles (4 to each side of the player, 3 up and down).
//! - `k_min = 4`: fewer steps barely change the frame (one or two tiles of scrolling); the
//!   sub-goal would carry no information the policy needs.
//! - `k_max = 8`: after 8 steps in one direction the whole 9-tile-wide view has been replaced;
//!   beyond that the sub-goal shares nothing with the current frame and the Imaginator would
//!   have to invent a world it cannot see.
//! - `b = 3`: three backward drifts reach 12–24 steps before the event, the expert's typical
//!   time to complete one instruction (median 5–29 steps through the runtime), so the chain
//!   covers the approach from where the instruction starts.
//!
//! Issue 4 measures the PolicyNet's goal-reaching range and retunes these.

use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::seeds::mix;

/// Drift parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriftConfig {
    /// Smallest drift in steps.
    pub k_min: u32,
    /// Largest drift in steps (inclusive).
    pub k_max: u32,
    /// Backward drifts per event (`b`).
    pub backward: u32,
    /// Drift of the "backward once with a fixed timestep" ablation.
    pub fixed_k: u32,
    /// Seed of the k draws.
    pub seed: u64,
}

impl Default for DriftConfig {
    fn default() -> Self {
        Self {
            k_min: 4,
            k_max: 8,
            backward: 3,
            fixed_k: 8,
            seed: 0,
        }
    }
}

impl DriftConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<(), String> {
        if self.k_min == 0 || self.k_min > self.k_max {
            return Err(format!(
                "need 1 <= k_min <= k_max, got k_min {} k_max {}",
                self.k_min, self.k_max
            ));
        }
        if self.backward == 0 || self.fixed_k == 0 {
            return Err("backward and fixed_k must be at least 1".into());
        }
        Ok(())
    }
}

/// A dataset variant of Table 3; a triplet can belong to several (bit flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    /// Backward b times and forward once (the paper's method).
    GoalDrift,
    /// Only the backward triplets.
    BackwardOnly,
    /// Only the forward triplet.
    ForwardOnly,
    /// One triplet per event: observation `fixed_k` steps before it, the event frame as goal.
    BackwardOnceFixed,
}

impl Variant {
    /// All variants.
    pub const ALL: [Variant; 4] = [
        Variant::GoalDrift,
        Variant::BackwardOnly,
        Variant::ForwardOnly,
        Variant::BackwardOnceFixed,
    ];

    /// Its bit in [`Triplet::variants`].
    pub fn bit(self) -> u8 {
        match self {
            Variant::GoalDrift => 1,
            Variant::BackwardOnly => 2,
            Variant::ForwardOnly => 4,
            Variant::BackwardOnceFixed => 8,
        }
    }

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Variant::GoalDrift => "goal_drift",
            Variant::BackwardOnly => "backward_only",
            Variant::ForwardOnly => "forward_only",
            Variant::BackwardOnceFixed => "backward_once_fixed",
        }
    }

    /// The variant called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|v| v.name() == name)
    }
}

/// One (current observation, sub-goal, instruction) triplet as indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Triplet {
    /// Index into the episode list.
    pub episode: u32,
    /// Step of the current observation O_t.
    pub obs: u32,
    /// Step of the sub-goal I_t.
    pub goal: u32,
    /// Event kind (index into the event names); the instruction is one of its phrasings.
    pub event: u8,
    /// goal − obs in steps.
    pub k: u16,
    /// −i for the i-th backward drift, +1 for the forward drift, 0 for the fixed ablation.
    pub drift: i8,
    /// [`Variant`] bits.
    pub variants: u8,
}

impl Triplet {
    /// Whether it belongs to `variant`.
    pub fn is_in(&self, variant: Variant) -> bool {
        self.variants & variant.bit() != 0
    }
}

/// Drifts that fell outside their episode and were dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Dropped {
    /// Backward drifts that would start before step 0.
    pub backward: u64,
    /// Forward drifts that would end after the last step.
    pub forward: u64,
    /// Fixed-step ablation triplets that would start before step 0.
    pub fixed: u64,
}

impl std::ops::AddAssign for Dropped {
    fn add_assign(&mut self, o: Self) {
        self.backward += o.backward;
        self.forward += o.forward;
        self.fixed += o.fixed;
    }
}

/// Triplets of one episode of `steps` steps (0..steps), for each event `(step, kind)` whose
/// kind is in `targets`. Deterministic in (config seed, `episode_seed`): the world seed, so an
/// episode's triplets do not depend on which other episodes are indexed or in what order.
pub fn drift_episode(
    episode: u32,
    episode_seed: u64,
    steps: u32,
    events: &[(u32, u8)],
    targets: &[u8],
    cfg: &DriftConfig,
) -> (Vec<Triplet>, Dropped) {
    let mut rng = SmallRng::seed_from_u64(mix(cfg.seed, episode_seed));
    let mut out = Vec::new();
    let mut dropped = Dropped::default();
    let last = steps.saturating_sub(1);
    let mut seen = Vec::new();
    for &(t_star, event) in events {
        if !targets.contains(&event) || seen.contains(&(t_star, event)) {
            continue;
        }
        seen.push((t_star, event));
        let triplet = |obs: u32, goal: u32, drift: i8, variants: u8| Triplet {
            episode,
            obs,
            goal,
            event,
            k: (goal - obs) as u16,
            drift,
            variants,
        };
        let backward_bits = Variant::GoalDrift.bit() | Variant::BackwardOnly.bit();
        let mut t_goal = t_star;
        for i in 1..=cfg.backward {
            let k = rng.random_range(cfg.k_min..=cfg.k_max);
            let Some(t_curr) = t_goal.checked_sub(k) else {
                dropped.backward += u64::from(cfg.backward - i + 1);
                break;
            };
            out.push(triplet(t_curr, t_goal, -(i as i8), backward_bits));
            t_goal = t_curr;
        }
        let k = rng.random_range(cfg.k_min..=cfg.k_max);
        if t_star + k <= last {
            let bits = Variant::GoalDrift.bit() | Variant::ForwardOnly.bit();
            out.push(triplet(t_star, t_star + k, 1, bits));
        } else {
            dropped.forward += 1;
        }
        match t_star.checked_sub(cfg.fixed_k) {
            Some(obs) => out.push(triplet(obs, t_star, 0, Variant::BackwardOnceFixed.bit())),
            None => dropped.fixed += 1,
        }
    }
    (out, dropped)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backward_chain_links_and_forward_follows() {
        let cfg = DriftConfig::default();
        let (t, dropped) = drift_episode(0, 11, 200, &[(100, 6)], &[6], &cfg);
        assert_eq!(dropped, Dropped::default());
        let back: Vec<_> = t.iter().filter(|t| t.drift < 0).collect();
        assert_eq!(back.len(), 3);
        assert_eq!(back[0].goal, 100);
        for pair in back.windows(2) {
            assert_eq!(
                pair[1].goal, pair[0].obs,
                "each drift starts where the last began"
            );
        }
        let fwd: Vec<_> = t.iter().filter(|t| t.drift == 1).collect();
        assert_eq!(fwd.len(), 1);
        assert_eq!(fwd[0].obs, 100);
        for t in &t {
            assert!(t.drift == 0 || (4..=8).contains(&t.k), "{t:?}");
            assert_eq!(u32::from(t.k), t.goal - t.obs);
        }
    }

    #[test]
    fn drops_at_the_episode_ends_and_counts() {
        let cfg = DriftConfig::default();
        // At step 5 the first backward drift (k >= 4) may fit, two more cannot; forward at
        // step 198 of 200 cannot.
        let (t, dropped) = drift_episode(0, 3, 200, &[(5, 6), (198, 6)], &[6], &cfg);
        assert!(t.iter().all(|t| t.goal < 200));
        let backward = t.iter().filter(|t| t.drift < 0).count() as u64;
        assert_eq!(backward + dropped.backward, 6);
        assert!(dropped.backward >= 2);
        assert_eq!(dropped.forward, 1);
        assert_eq!(dropped.fixed, 1);
    }

    #[test]
    fn ignores_other_events_and_repeats_for_a_seed() {
        let cfg = DriftConfig::default();
        let events = [(50, 6), (50, 6), (60, 9), (90, 7)];
        let (a, _) = drift_episode(2, 99, 300, &events, &[6, 7], &cfg);
        let (b, _) = drift_episode(2, 99, 300, &events, &[6, 7], &cfg);
        assert_eq!(a, b);
        assert!(a.iter().all(|t| t.event != 9));
        assert_eq!(
            a.iter().filter(|t| t.drift == 1).count(),
            2,
            "one forward per event"
        );
    }
}
