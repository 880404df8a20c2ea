//! A recorded step as the task metrics read a world (`coi_world::WorldView`), so a recording
//! is scored by the same `Task::units` as a live run.

use coi_protocol::payload::ACHIEVEMENTS;
use coi_world::WorldView;

use crate::Episode;

/// Step `t` of a recorded episode.
#[derive(Debug, Clone, Copy)]
pub struct RecordedStep<'a> {
    episode: &'a Episode,
    t: usize,
}

impl Episode {
    /// Every recorded step in order, as worlds a task metric reads.
    pub fn world_views(&self) -> impl Iterator<Item = RecordedStep<'_>> {
        (0..self.len()).map(move |t| RecordedStep { episode: self, t })
    }
}

impl WorldView for RecordedStep<'_> {
    fn achievement(&self, name: &str) -> u32 {
        ACHIEVEMENTS
            .iter()
            .position(|a| *a == name)
            .map_or(0, |col| self.episode.achievements[[self.t, col]])
    }

    fn player(&self) -> (i32, i32) {
        let p = &self.episode.player_pos;
        (p[[self.t, 0]], p[[self.t, 1]])
    }
}
