//! The instruction phrasings of every event (`instructions/phrasings.toml`, compiled in).

use std::collections::BTreeMap;
use std::sync::OnceLock;

use serde::Deserialize;

const SOURCE: &str = include_str!("../../instructions/phrasings.toml");

/// The phrasings of one event.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventPhrasings {
    /// Phrasings that may appear in collected data and training.
    pub train: Vec<String>,
    /// Phrasings kept out of all training data, for the generalization test.
    pub held_out: Vec<String>,
}

/// All events' phrasings, by event name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Phrasings {
    events: BTreeMap<String, EventPhrasings>,
}

/// The phrasings file does not parse.
#[derive(Debug, Clone, thiserror::Error)]
#[error("instructions/phrasings.toml: {0}")]
pub struct PhrasingsError(String);

impl Phrasings {
    /// The compiled-in phrasings.
    pub fn builtin() -> Result<&'static Phrasings, PhrasingsError> {
        static PARSED: OnceLock<Result<Phrasings, PhrasingsError>> = OnceLock::new();
        PARSED
            .get_or_init(|| {
                toml::from_str(SOURCE)
                    .map(|events| Phrasings { events })
                    .map_err(|e| PhrasingsError(e.to_string()))
            })
            .as_ref()
            .map_err(Clone::clone)
    }

    /// Event names, sorted.
    pub fn events(&self) -> impl Iterator<Item = &str> {
        self.events.keys().map(String::as_str)
    }

    /// The phrasings of `event`.
    pub fn of(&self, event: &str) -> Option<&EventPhrasings> {
        self.events.get(event)
    }

    /// The event a phrasing (train or held out) belongs to, ignoring case and surrounding
    /// whitespace.
    pub fn event_of(&self, text: &str) -> Option<&str> {
        let wanted = text.trim().to_lowercase();
        self.events.iter().find_map(|(event, p)| {
            p.train
                .iter()
                .chain(&p.held_out)
                .any(|t| t.to_lowercase() == wanted)
                .then_some(event.as_str())
        })
    }

    /// Whether `text` is a held-out phrasing of any event.
    pub fn is_held_out(&self, text: &str) -> bool {
        let wanted = text.trim().to_lowercase();
        self.events
            .values()
            .any(|p| p.held_out.iter().any(|t| t.to_lowercase() == wanted))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::task::Task;

    #[test]
    fn every_event_has_six_train_and_two_held_out_phrasings() {
        let p = Phrasings::builtin().expect("parses");
        assert!(p.events().count() >= 9);
        for event in p.events() {
            let e = p.of(event).expect("event");
            assert!(
                e.train.len() >= 6,
                "{event}: {} train phrasings",
                e.train.len()
            );
            assert!(
                e.held_out.len() >= 2,
                "{event}: {} held out",
                e.held_out.len()
            );
            for t in &e.held_out {
                assert!(!e.train.contains(t), "{event}: {t:?} is both");
            }
        }
    }

    #[test]
    fn no_phrasing_belongs_to_two_events() {
        let p = Phrasings::builtin().expect("parses");
        for event in p.events() {
            let e = p.of(event).expect("event");
            for t in e.train.iter().chain(&e.held_out) {
                assert_eq!(p.event_of(t), Some(event), "{t:?}");
            }
        }
    }

    #[test]
    fn every_phrasing_maps_to_its_task() {
        let p = Phrasings::builtin().expect("parses");
        for task in Task::ALL {
            let e = p.of(task.event()).expect("every task has phrasings");
            for t in e.train.iter().chain(&e.held_out) {
                assert_eq!(Task::from_instruction(t), Some(task), "{t:?}");
            }
        }
    }
}
