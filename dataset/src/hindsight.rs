//! Hindsight goals for the PolicyNet, packed in the manner of STEVE-1: over each episode, goal
//! steps are placed at cumulative random gaps, and every step is paired with the first goal
//! step at least `delta_min` ahead of it. A share of pairs drop their goal, which trains the
//! same network as the unconditional policy (and enables classifier-free guidance).
//!
//! Crafter defaults: gaps in [2, 40] steps, the range over which issue 4 measures goal
//! reaching (STEVE-1 used 15–200 frames at 20 fps; one Crafter step is one tile).

use rand::{Rng, SeedableRng, rngs::SmallRng};
use serde::{Deserialize, Serialize};

use crate::seeds::mix;

/// Sampler parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HindsightConfig {
    /// Smallest gap between consecutive goal steps.
    pub gap_min: u32,
    /// Largest gap (inclusive).
    pub gap_max: u32,
    /// A step's goal is at least this many steps ahead (1: the next goal step).
    pub delta_min: u32,
    /// Share of pairs whose goal is dropped.
    pub drop_goal: f64,
    /// Seed; each epoch draws new gaps.
    pub seed: u64,
}

impl Default for HindsightConfig {
    fn default() -> Self {
        Self {
            gap_min: 2,
            gap_max: 40,
            delta_min: 1,
            drop_goal: 0.1,
            seed: 0,
        }
    }
}

/// A training pair: act at `step` toward the frame at `goal` (None: unconditional).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HindsightPair {
    /// Index into the episode list.
    pub episode: u32,
    /// The step acted on.
    pub step: u32,
    /// The goal step, `step + Δ` with Δ >= delta_min; None when dropped.
    pub goal: Option<u32>,
}

/// Pairs of one epoch over episodes given as `(index, world seed, steps)`. Steps whose action
/// is missing (the last frame of an episode) are the caller's to exclude; a step with no goal
/// step far enough ahead is left out.
pub fn hindsight_pairs(
    episodes: &[(u32, u64, u32)],
    cfg: &HindsightConfig,
    epoch: u64,
) -> Vec<HindsightPair> {
    let mut out = Vec::new();
    for &(episode, seed, steps) in episodes {
        let mut rng = SmallRng::seed_from_u64(mix(mix(cfg.seed, epoch), seed));
        let mut goals = Vec::new();
        let mut g = 0u32;
        while g < steps {
            g += rng.random_range(cfg.gap_min.max(1)..=cfg.gap_max.max(cfg.gap_min.max(1)));
            goals.push(g.min(steps - 1));
        }
        let mut next = 0;
        for step in 0..steps {
            while next < goals.len() && goals[next] < step + cfg.delta_min {
                next += 1;
            }
            let Some(&goal) = goals.get(next) else {
                break;
            };
            let dropped = rng.random::<f64>() < cfg.drop_goal;
            out.push(HindsightPair {
                episode,
                step,
                goal: (!dropped).then_some(goal),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goals_lie_ahead_within_the_range_and_inside_the_episode() {
        let cfg = HindsightConfig {
            delta_min: 3,
            ..HindsightConfig::default()
        };
        let pairs = hindsight_pairs(&[(0, 1, 500), (1, 2, 60)], &cfg, 0);
        let mut dropped = 0;
        for p in &pairs {
            let steps = if p.episode == 0 { 500 } else { 60 };
            match p.goal {
                Some(g) => {
                    assert!(g >= p.step + 3 && g < steps, "{p:?}");
                    assert!(g - p.step <= cfg.gap_max + cfg.delta_min, "{p:?}");
                }
                None => dropped += 1,
            }
        }
        let share = f64::from(dropped) / pairs.len() as f64;
        assert!((0.05..0.16).contains(&share), "dropped share {share}");
        assert!(pairs.len() > 540, "most steps get a goal: {}", pairs.len());
    }

    #[test]
    fn packed_steps_share_their_goal_and_epochs_differ() {
        let cfg = HindsightConfig {
            drop_goal: 0.0,
            ..HindsightConfig::default()
        };
        let a = hindsight_pairs(&[(0, 9, 300)], &cfg, 0);
        let b = hindsight_pairs(&[(0, 9, 300)], &cfg, 1);
        assert_eq!(a, hindsight_pairs(&[(0, 9, 300)], &cfg, 0));
        assert_ne!(a, b);
        let distinct: std::collections::BTreeSet<_> = a.iter().map(|p| p.goal).collect();
        assert!(
            distinct.len() < a.len() / 2,
            "goals are shared by runs of steps"
        );
    }
}
