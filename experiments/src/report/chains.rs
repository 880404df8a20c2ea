//! Prompt chaining (the paper's Table 1, "chains of instructions", carried to Crafter): an
//! instruction gives way to the next once its achievement rose by its count or after its
//! budget of frames, published into the running deployment as a user would (`coi instruct`'s
//! service); each step is judged on its own, and the chain as a whole.

use coi_runtime::results::EpisodeResult;
use coi_runtime::task::InstructionSpec;

/// Frames each step may take before the next instruction comes.
pub const BUDGET: u64 = 200;

/// One instruction of a chain and what completes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    /// The instruction (a train phrasing of `achievement`).
    pub text: &'static str,
    /// The achievement whose counter it raises.
    pub achievement: &'static str,
    /// By how much (the wood a table or a pickaxe will use on).
    pub count: u32,
}

/// A chain of instructions.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chain {
    /// Its name in tables and folders.
    pub name: &'static str,
    /// Its steps, in order; the last has count 1.
    pub steps: &'static [Step],
}

const WOOD_FOR_TABLE: Step = Step {
    text: "chop a tree",
    achievement: "collect_wood",
    count: 2,
};
/// A table (2 wood) and a pickaxe (1 wood).
const WOOD_FOR_PICKAXE: Step = Step {
    count: 3,
    ..WOOD_FOR_TABLE
};
const TABLE: Step = Step {
    text: "place a crafting table",
    achievement: "place_table",
    count: 1,
};
const PICKAXE: Step = Step {
    text: "make a wood pickaxe",
    achievement: "make_wood_pickaxe",
    count: 1,
};

/// The chains of the report: the paper's three, adapted, and a four-step one in the manner of
/// CALVIN's five-instruction chains.
pub const CHAINS: [Chain; 4] = [
    Chain {
        name: "wood-table",
        steps: &[WOOD_FOR_TABLE, TABLE],
    },
    Chain {
        name: "wood-pickaxe",
        steps: &[WOOD_FOR_PICKAXE, TABLE, PICKAXE],
    },
    Chain {
        name: "drink-cow",
        steps: &[
            Step {
                text: "drink water",
                achievement: "collect_drink",
                count: 1,
            },
            Step {
                text: "eat a cow",
                achievement: "eat_cow",
                count: 1,
            },
        ],
    },
    Chain {
        name: "wood-table-pickaxe-stone",
        steps: &[
            WOOD_FOR_PICKAXE,
            TABLE,
            PICKAXE,
            Step {
                text: "collect stone",
                achievement: "collect_stone",
                count: 1,
            },
        ],
    },
];

/// The chain with the most steps (the faults and the showcase run it).
pub fn longest() -> Chain {
    CHAINS
        .into_iter()
        .max_by_key(|c| c.steps.len())
        .unwrap_or(CHAINS[0])
}

impl Chain {
    /// The schedule: each step until its count or its budget.
    pub fn instructions(&self) -> Vec<InstructionSpec> {
        self.steps
            .iter()
            .map(|s| InstructionSpec {
                text: s.text.into(),
                frames: Some(BUDGET),
                achievement: Some(s.achievement.into()),
                count: Some(s.count),
                until_success: false,
            })
            .collect()
    }

    /// Steps of an episode: every step's budget.
    pub fn episode_length(&self) -> u32 {
        (self.steps.len() as u64 * BUDGET) as u32
    }

    /// Which steps of `episode` succeeded. A step before the last ends when its count is
    /// reached (success) or its budget runs out; the last runs to the episode's end, so it
    /// counts only if its first success came within its budget.
    pub fn score(&self, episode: &EpisodeResult) -> Vec<bool> {
        self.steps
            .iter()
            .enumerate()
            .map(|(i, step)| {
                let Some(segment) = episode.segments.get(i) else {
                    return false;
                };
                if i + 1 < self.steps.len() {
                    segment.units >= f64::from(step.count)
                } else {
                    segment.steps_to_success.is_some_and(|s| s <= BUDGET)
                }
            })
            .collect()
    }

    /// Frames from the first instruction to the last step's first success, where every step
    /// succeeded: what separates methods that all finish.
    pub fn frames_to_finish(&self, episode: &EpisodeResult) -> Option<u64> {
        if !self.score(episode).iter().all(|&ok| ok) {
            return None;
        }
        let first = episode.segments.first()?;
        let last = episode.segments.get(self.steps.len() - 1)?;
        Some(last.start_step - first.start_step + last.steps_to_success?)
    }
}

#[cfg(test)]
mod tests {
    use coi_runtime::results::Segment;
    use coi_world::{Phrasings, Task};

    use super::*;

    #[test]
    fn every_step_is_a_train_phrasing_of_its_achievement_and_each_chain_ends_on_one() {
        let phrasings = Phrasings::builtin().expect("phrasings");
        for chain in CHAINS {
            for step in chain.steps {
                let event = phrasings.of(step.achievement).expect("event");
                assert!(event.train.iter().any(|t| t == step.text), "{step:?}");
                let task = Task::from_instruction(step.text).expect("task");
                assert_eq!(task.event(), step.achievement);
            }
            assert_eq!(chain.steps.last().map(|s| s.count), Some(1), "{chain:?}");
        }
    }

    fn segment(units: f64, steps_to_success: Option<u64>) -> Segment {
        Segment {
            instruction: String::new(),
            task: None,
            start_step: 0,
            end_step: 0,
            steps_to_success,
            units,
        }
    }

    #[test]
    fn a_step_counts_when_its_count_came_in_time_and_the_last_within_its_budget() {
        let chain = CHAINS[0];
        // 2 wood, then a table at frame 30 of its step.
        let mut episode = EpisodeResult {
            segments: vec![segment(2.0, Some(12)), segment(1.0, Some(30))],
            ..EpisodeResult::default()
        };
        assert_eq!(chain.score(&episode), [true, true]);
        // 1 wood of 2 within the budget; the table came after the last step's budget.
        episode.segments = vec![segment(1.0, Some(12)), segment(1.0, Some(BUDGET + 1))];
        assert_eq!(chain.score(&episode), [false, false]);
        // The episode ended before the second instruction.
        episode.segments.truncate(1);
        assert_eq!(chain.score(&episode), [false, false]);
    }

    #[test]
    fn a_finished_chain_takes_its_frames_to_the_last_first_success() {
        let chain = CHAINS[0];
        let mut table = segment(1.0, Some(30));
        table.start_step = 40;
        let mut episode = EpisodeResult {
            segments: vec![segment(2.0, Some(12)), table],
            ..EpisodeResult::default()
        };
        assert_eq!(chain.frames_to_finish(&episode), Some(70));
        episode.segments[0].units = 1.0;
        assert_eq!(chain.frames_to_finish(&episode), None, "unfinished");
    }
}
