//! The instructions coi's evaluations use, how an instruction text maps to one, and when it
//! counts as done.

use serde::{Deserialize, Serialize};

use crate::phrasings::Phrasings;

/// What a task's metric reads of a world: its achievement counters and the player's tile
/// (`coi_protocol::payload::WorldState` is one).
pub trait WorldView {
    /// Crafter's counter of achievement `name`; 0 for an unknown name.
    fn achievement(&self, name: &str) -> u32;
    /// The player's tile `(x, y)`.
    fn player(&self) -> (i32, i32);
}

/// World states are large and often boxed.
impl<T: WorldView + ?Sized> WorldView for Box<T> {
    fn achievement(&self, name: &str) -> u32 {
        (**self).achievement(name)
    }

    fn player(&self) -> (i32, i32) {
        (**self).player()
    }
}

/// Tiles from the segment's start position that count as "explored".
pub const EXPLORE_DISTANCE: f64 = 20.0;

/// A task the scripted expert can carry out and the metrics can score.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// Chop trees.
    CollectWood,
    /// `do` on grass until a sapling drops (10% per try).
    CollectSapling,
    /// Drink from water.
    CollectDrink,
    /// Mine stone (needs a wood pickaxe: wood → table → pickaxe → stone).
    CollectStone,
    /// Place a crafting table (2 wood).
    PlaceTable,
    /// Hit a cow until it is eaten.
    EatCow,
    /// Walk away from where the instruction started.
    Explore,
    /// Place a stone block (mines one first if needed).
    PlaceStone,
    /// Craft a wood pickaxe at a table.
    MakeWoodPickaxe,
}

impl Task {
    /// Every task, in a fixed order.
    pub const ALL: [Task; 9] = [
        Task::CollectWood,
        Task::CollectSapling,
        Task::CollectDrink,
        Task::CollectStone,
        Task::PlaceTable,
        Task::EatCow,
        Task::Explore,
        Task::PlaceStone,
        Task::MakeWoodPickaxe,
    ];

    /// A canonical instruction for the task.
    pub fn instruction(self) -> &'static str {
        match self {
            Task::CollectWood => "collect wood",
            Task::CollectSapling => "collect a sapling",
            Task::CollectDrink => "drink water",
            Task::CollectStone => "collect stone",
            Task::PlaceTable => "place a crafting table",
            Task::EatCow => "eat a cow",
            Task::Explore => "go explore",
            Task::PlaceStone => "place stone",
            Task::MakeWoodPickaxe => "make a wood pickaxe",
        }
    }

    /// The event name that measures the task: its achievement, or `explore`.
    pub fn event(self) -> &'static str {
        self.achievement().unwrap_or("explore")
    }

    /// The task measured by an event name.
    pub fn from_event(event: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.event() == event)
    }

    /// The task an instruction asks for: a known phrasing (`instructions/phrasings.toml`)
    /// first, else keywords (first match wins, most specific first); `None` if it names no
    /// known task.
    pub fn from_instruction(text: &str) -> Option<Task> {
        if let Some(task) = Phrasings::builtin()
            .ok()
            .and_then(|p| p.event_of(text))
            .and_then(Task::from_event)
        {
            return Some(task);
        }
        let t = text.to_lowercase();
        let has = |words: &[&str]| words.iter().any(|w| t.contains(w));
        let placing = has(&["place", "put", "build", "set down", "lay"]);
        Some(if has(&["pickaxe", "pick axe", "pick-axe"]) {
            Task::MakeWoodPickaxe
        } else if has(&["table", "workbench", "bench"]) {
            Task::PlaceTable
        } else if has(&["stone", "rock", "cobble"]) && placing {
            Task::PlaceStone
        } else if has(&["stone", "rock", "mine", "cobble", "quarry"]) {
            Task::CollectStone
        } else if has(&["sapling", "seedling", "sprout"]) {
            Task::CollectSapling
        } else if has(&["wood", "tree", "log", "chop", "lumber", "timber"]) {
            Task::CollectWood
        } else if has(&["drink", "water", "thirst", "sip", "hydrate"]) {
            Task::CollectDrink
        } else if has(&["cow", "beef", "eat", "hunt", "food"]) {
            Task::EatCow
        } else if has(&["explore", "wander", "roam", "travel", "venture", "far"]) {
            Task::Explore
        } else {
            return None;
        })
    }

    /// The achievement whose counter measures the task (`None` for explore: distance).
    pub fn achievement(self) -> Option<&'static str> {
        Some(match self {
            Task::CollectWood => "collect_wood",
            Task::CollectSapling => "collect_sapling",
            Task::CollectDrink => "collect_drink",
            Task::CollectStone => "collect_stone",
            Task::PlaceTable => "place_table",
            Task::EatCow => "eat_cow",
            Task::PlaceStone => "place_stone",
            Task::MakeWoodPickaxe => "make_wood_pickaxe",
            Task::Explore => return None,
        })
    }

    /// Units gained since `start`: achievement counts, or whole tiles of distance for explore.
    pub fn progress(self, start: &impl WorldView, now: &impl WorldView) -> f64 {
        match self.achievement() {
            Some(name) => f64::from(
                now.achievement(name)
                    .saturating_sub(start.achievement(name)),
            ),
            None => distance(start, now),
        }
    }

    /// The task's units over a run of world states, from its first: the most
    /// [`progress`](Self::progress) any state shows (counts only grow; explore counts its
    /// farthest point, though the player may walk back). The one metric of every episode
    /// result, evaluation cell and report.
    pub fn units<W: WorldView>(self, states: impl IntoIterator<Item = W>) -> f64 {
        let mut states = states.into_iter();
        let Some(start) = states.next() else {
            return 0.0;
        };
        states.fold(0.0, |most, now| self.more_units(most, &start, &now))
    }

    /// [`units`](Self::units) one state at a time, for a run watched live: `so_far` after
    /// `now`, in a run that started at `start`.
    pub fn more_units(self, so_far: f64, start: &impl WorldView, now: &impl WorldView) -> f64 {
        so_far.max(self.progress(start, now))
    }

    /// Whether the task is done since `start` (one unit, or [`EXPLORE_DISTANCE`] tiles).
    pub fn succeeded(self, start: &impl WorldView, now: &impl WorldView) -> bool {
        match self {
            Task::Explore => distance(start, now) >= EXPLORE_DISTANCE,
            _ => self.progress(start, now) >= 1.0,
        }
    }
}

/// Euclidean distance in tiles between two player positions.
pub fn distance(a: &impl WorldView, b: &impl WorldView) -> f64 {
    let ((ax, ay), (bx, by)) = (a.player(), b.player());
    let dx = f64::from(ax - bx);
    let dy = f64::from(ay - by);
    (dx * dx + dy * dy).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A world with only a player tile and one achievement counter.
    #[derive(Debug, Clone, Copy)]
    struct At(i32, i32, u32);

    impl WorldView for At {
        fn achievement(&self, name: &str) -> u32 {
            if name == "collect_wood" { self.2 } else { 0 }
        }

        fn player(&self) -> (i32, i32) {
            (self.0, self.1)
        }
    }

    #[test]
    fn units_are_the_most_progress_of_the_run() {
        let run = [At(0, 0, 2), At(3, 4, 2), At(1, 0, 5), At(0, 0, 5)];
        assert_eq!(
            Task::Explore.units(run),
            5.0,
            "the farthest point, not the last"
        );
        assert_eq!(Task::CollectWood.units(run), 3.0);
        assert_eq!(Task::CollectSapling.units(run), 0.0);
        assert_eq!(Task::Explore.units(std::iter::empty::<At>()), 0.0);
        let live = run[1..].iter().fold(0.0, |most, now| {
            Task::Explore.more_units(most, &run[0], now)
        });
        assert_eq!(live, Task::Explore.units(run), "live and recorded agree");
    }

    #[test]
    fn canonical_instructions_map_back() {
        for task in Task::ALL {
            assert_eq!(
                Task::from_instruction(task.instruction()),
                Some(task),
                "{task:?}"
            );
        }
    }

    #[test]
    fn phrasings_map_to_the_specific_task() {
        assert_eq!(
            Task::from_instruction("Chop a tree"),
            Some(Task::CollectWood)
        );
        assert_eq!(
            Task::from_instruction("craft a wooden pickaxe"),
            Some(Task::MakeWoodPickaxe)
        );
        assert_eq!(
            Task::from_instruction("put down a stone block"),
            Some(Task::PlaceStone)
        );
        assert_eq!(
            Task::from_instruction("mine some rock"),
            Some(Task::CollectStone)
        );
        assert_eq!(Task::from_instruction("sing a song"), None);
    }
}
