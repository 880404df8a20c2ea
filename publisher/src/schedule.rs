//! Which instruction is in force: a fixed list from the task file, or a random sequence of
//! train phrasings (data collection), each episode starting afresh.

use coi_world::Phrasings;
use rand::rngs::SmallRng;
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};

use crate::task::{InstructionSpec, RandomSchedule, TaskFile};

/// The schedule of one run.
#[derive(Debug)]
pub struct Schedule {
    fixed: Vec<InstructionSpec>,
    random: Option<(RandomSchedule, SmallRng)>,
}

impl Schedule {
    /// The schedule a task file declares.
    pub fn new(task: &TaskFile) -> Self {
        Self {
            fixed: task.instructions.clone(),
            random: task
                .random_schedule
                .clone()
                .map(|r| (r, SmallRng::seed_from_u64(0))),
        }
    }

    /// The first instruction of `episode` (a random schedule is reseeded per episode, so a
    /// resumed collection repeats it exactly).
    pub fn first(&mut self, episode: u64) -> anyhow::Result<(usize, InstructionSpec)> {
        match &mut self.random {
            Some((spec, rng)) => {
                *rng = SmallRng::seed_from_u64(
                    spec.seed ^ episode.wrapping_mul(0x9e37_79b9_7f4a_7c15),
                );
                Ok((0, pick(spec, rng, None)?))
            }
            None => self
                .fixed
                .first()
                .cloned()
                .map(|s| (0, s))
                .ok_or_else(|| anyhow::anyhow!("the task has no instructions")),
        }
    }

    /// The instruction after `index`, or `None` to keep the current one.
    pub fn next(
        &mut self,
        index: usize,
        current: &InstructionSpec,
    ) -> anyhow::Result<Option<(usize, InstructionSpec)>> {
        match &mut self.random {
            Some((spec, rng)) => Ok(Some((index + 1, pick(spec, rng, Some(&current.text))?))),
            None => Ok(self.fixed.get(index + 1).cloned().map(|s| (index + 1, s))),
        }
    }
}

/// A random train phrasing of a random event (another event than the current one).
fn pick(
    spec: &RandomSchedule,
    rng: &mut SmallRng,
    current: Option<&str>,
) -> anyhow::Result<InstructionSpec> {
    let phrasings = Phrasings::builtin()?;
    let current_event = current.and_then(|t| phrasings.event_of(t));
    let events: Vec<&String> = spec
        .events
        .iter()
        .filter(|e| Some(e.as_str()) != current_event || spec.events.len() == 1)
        .collect();
    let event = events
        .choose(rng)
        .ok_or_else(|| anyhow::anyhow!("the random schedule names no event"))?;
    let train = &phrasings
        .of(event)
        .ok_or_else(|| anyhow::anyhow!("event {event:?} has no phrasings"))?
        .train;
    let text = train
        .get(rng.random_range(0..train.len().max(1)))
        .ok_or_else(|| anyhow::anyhow!("event {event:?} has no train phrasing"))?;
    Ok(InstructionSpec {
        text: text.clone(),
        frames: Some(spec.timeout),
        achievement: None,
        count: None,
        until_success: true,
    })
}
