//! Which instruction is in force: a fixed list from the task file, or a random sequence of
//! train phrasings (data collection), each episode starting afresh.

use coi_world::Phrasings;
use rand::rngs::SmallRng;
use rand::seq::IndexedRandom;
use rand::{Rng, SeedableRng};

use crate::error::TaskError;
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
    pub fn first(&mut self, episode: u64) -> Result<(usize, InstructionSpec), TaskError> {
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
                .ok_or(TaskError::NoInstructions),
        }
    }

    /// The instruction after `index`, or `None` to keep the current one.
    pub fn next(
        &mut self,
        index: usize,
        current: &InstructionSpec,
    ) -> Result<Option<(usize, InstructionSpec)>, TaskError> {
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
) -> Result<InstructionSpec, TaskError> {
    let phrasings = Phrasings::builtin()?;
    let current_event = current.and_then(|t| phrasings.event_of(t));
    let events: Vec<&String> = spec
        .events
        .iter()
        .filter(|e| Some(e.as_str()) != current_event || spec.events.len() == 1)
        .collect();
    let event = events.choose(rng).ok_or(TaskError::NoEvent)?;
    let no_phrasing = || TaskError::NoPhrasing(event.to_string());
    let train = &phrasings.of(event).ok_or_else(no_phrasing)?.train;
    let text = train
        .get(rng.random_range(0..train.len().max(1)))
        .ok_or_else(no_phrasing)?;
    Ok(InstructionSpec {
        text: text.clone(),
        frames: Some(spec.timeout),
        achievement: None,
        count: None,
        until_success: true,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task(extra: &str) -> TaskFile {
        let task: TaskFile = toml::from_str(&format!("name = \"t\"\n{extra}")).expect("parses");
        task.check().expect("runs");
        task
    }

    #[test]
    fn a_fixed_list_goes_in_order_then_keeps_the_last() {
        let mut schedule = Schedule::new(&task(
            "[[instructions]]\ntext = \"a\"\n[[instructions]]\ntext = \"b\"\n",
        ));
        let (i, first) = schedule.first(0).expect("first");
        assert_eq!((i, first.text.as_str()), (0, "a"));
        let (i, second) = schedule
            .next(i, &first)
            .expect("next")
            .expect("a second one");
        assert_eq!((i, second.text.as_str()), (1, "b"));
        assert!(schedule.next(i, &second).expect("next").is_none());
        // Every episode starts again from the top.
        assert_eq!(schedule.first(5).expect("first").1.text, "a");
    }

    #[test]
    fn a_random_schedule_repeats_per_episode_and_moves_to_another_event() {
        let events = ["collect_wood", "collect_drink", "collect_sapling"];
        let spec = format!("[random_schedule]\nevents = {events:?}\ntimeout = 40\nseed = 7\n");
        let draw = |episode: u64| {
            let mut schedule = Schedule::new(&task(&spec));
            let (mut i, mut current) = schedule.first(episode).expect("first");
            let mut texts = vec![current.text.clone()];
            for _ in 0..12 {
                (i, current) = schedule
                    .next(i, &current)
                    .expect("next")
                    .expect("always one");
                texts.push(current.text.clone());
            }
            texts
        };
        let phrasings = Phrasings::builtin().expect("phrasings");
        let texts = draw(3);
        assert_eq!(
            texts,
            draw(3),
            "an episode's draws repeat (resumed collection)"
        );
        assert_ne!(texts, draw(4), "another episode draws anew");
        let mut seen = std::collections::BTreeSet::new();
        for pair in texts.windows(2) {
            let (a, b) = (phrasings.event_of(&pair[0]), phrasings.event_of(&pair[1]));
            let b = b.expect("a known phrasing");
            assert_ne!(a, Some(b), "the next instruction is another event");
            assert!(events.contains(&b));
            assert!(
                phrasings.of(b).expect("event").train.contains(&pair[1]),
                "train phrasings only"
            );
            seen.insert(b);
        }
        assert_eq!(seen.len(), events.len(), "every event is drawn");
        let mut schedule = Schedule::new(&task(&spec));
        let (_, first) = schedule.first(0).expect("first");
        assert_eq!((first.frames, first.until_success), (Some(40), true));
    }

    #[test]
    fn a_random_schedule_of_one_event_repeats_it() {
        let mut schedule = Schedule::new(&task("[random_schedule]\nevents = [\"collect_wood\"]\n"));
        let (i, first) = schedule.first(0).expect("first");
        let (_, next) = schedule.next(i, &first).expect("next").expect("one");
        let phrasings = Phrasings::builtin().expect("phrasings");
        assert_eq!(phrasings.event_of(&next.text), Some("collect_wood"));
    }
}
