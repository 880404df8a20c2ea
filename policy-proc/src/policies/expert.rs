//! The scripted expert: breadth-first search on the privileged semantic window.
//!
//! It is the data collector and the upper bound of every evaluation. Each frame it replans
//! from scratch (creatures move): find the nearest state from which the target is in front,
//! take the first move of that path, and interact once the target is in front. Targets out of
//! view are searched for by exploring. Lava is never entered.

use coi_protocol::payload::{ActionSource, WorldState, semantic};
use serde::{Deserialize, Serialize};

use super::grid::{CENTER, Grid, Tile};
use crate::policy::{Decision, Observation, Policy, PolicyError};
use crate::task::Task;

const NOOP: u8 = 0;
const DO: u8 = 5;
const SLEEP: u8 = 6;
const PLACE_STONE: u8 = 7;
const PLACE_TABLE: u8 = 8;
const MAKE_WOOD_PICKAXE: u8 = 11;

/// Walk to a known table instead of building a new one when it is at most this far.
const TABLE_WALK_LIMIT: usize = 20;

/// Expert settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertConfig {
    /// Survival behaviour: fight adjacent zombies and skeletons, drink and eat when low, sleep
    /// when exhausted.
    pub survival: bool,
}

/// A need that interrupts the instruction until it is met (hysteresis: start low, stop full).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Need {
    Drink,
    Food,
}

/// The scripted expert policy.
#[derive(Debug)]
pub struct Expert {
    config: ExpertConfig,
    instruction_id: u32,
    task: Option<Task>,
    /// World position where the current instruction started (explore measures from here).
    origin: (i32, i32),
    /// Committed exploration target in world coordinates.
    explore_target: Option<(i32, i32)>,
    need: Option<Need>,
}

impl Expert {
    /// An expert with the given settings and no instruction yet.
    pub fn new(config: ExpertConfig) -> Self {
        Self {
            config,
            instruction_id: 0,
            task: None,
            origin: (0, 0),
            explore_target: None,
            need: None,
        }
    }

    /// The task it currently pursues.
    pub fn task(&self) -> Option<Task> {
        self.task
    }

    /// Sets the task directly (the instruction text is not needed), starting a new segment.
    pub fn set_task(&mut self, task: Option<Task>, world: &WorldState) {
        self.task = task;
        self.origin = (world.player_x, world.player_y);
        self.explore_target = None;
    }

    /// The action for one world state.
    pub fn decide(&mut self, world: &WorldState) -> u8 {
        let grid = Grid::new(world);
        if self.config.survival
            && let Some(action) = self.survive(&grid, world)
        {
            return action;
        }
        match self.task {
            Some(task) => self.pursue(task, &grid, world),
            None => NOOP,
        }
    }

    fn survive(&mut self, grid: &Grid<'_>, world: &WorldState) -> Option<u8> {
        let hostile = |id: u8| matches!(id, semantic::ZOMBIE | semantic::SKELETON);
        if let Some((first, depth)) = grid.search(|_, ahead| hostile(grid.at(ahead)))
            && depth <= 1
        {
            return Some(first.unwrap_or(DO));
        }
        let (drink, food, energy) = (
            world.item("drink"),
            world.item("food"),
            world.item("energy"),
        );
        self.need = match self.need {
            Some(Need::Drink) if drink >= 9 => None,
            Some(Need::Food) if food >= 9 => None,
            None if drink <= 3 => Some(Need::Drink),
            None if food <= 3 => Some(Need::Food),
            keep => keep,
        };
        if energy <= 2 || world.sleeping == 1 {
            return Some(SLEEP);
        }
        let target = match self.need? {
            Need::Drink => semantic::WATER,
            Need::Food => semantic::COW,
        };
        grid.search(|_, ahead| grid.at(ahead) == target)
            .map(|(first, _)| first.unwrap_or(DO))
    }

    fn pursue(&mut self, task: Task, grid: &Grid<'_>, world: &WorldState) -> u8 {
        match task {
            Task::CollectWood => self.interact(grid, world, &[semantic::TREE], DO),
            Task::CollectSapling => self.interact(grid, world, &[semantic::GRASS], DO),
            Task::CollectDrink => self.interact(grid, world, &[semantic::WATER], DO),
            Task::EatCow => self.interact(grid, world, &[semantic::COW], DO),
            Task::Explore => self.explore(grid, world),
            Task::CollectStone => self.mine_stone(grid, world),
            Task::MakeWoodPickaxe => self.make_pickaxe(grid, world),
            Task::PlaceTable => {
                if world.item("wood") >= 2 {
                    let spots = [semantic::GRASS, semantic::SAND, semantic::PATH];
                    self.interact(grid, world, &spots, PLACE_TABLE)
                } else {
                    self.interact(grid, world, &[semantic::TREE], DO)
                }
            }
            Task::PlaceStone => {
                if world.item("stone") >= 1 {
                    let spots = [
                        semantic::GRASS,
                        semantic::SAND,
                        semantic::PATH,
                        semantic::WATER,
                        semantic::LAVA,
                    ];
                    self.interact(grid, world, &spots, PLACE_STONE)
                } else {
                    self.mine_stone(grid, world)
                }
            }
        }
    }

    fn mine_stone(&mut self, grid: &Grid<'_>, world: &WorldState) -> u8 {
        if world.item("wood_pickaxe") >= 1 {
            self.interact(grid, world, &[semantic::STONE], DO)
        } else {
            self.make_pickaxe(grid, world)
        }
    }

    /// wood → table → pickaxe: craft at a table in reach, walk to a near one, or build one.
    fn make_pickaxe(&mut self, grid: &Grid<'_>, world: &WorldState) -> u8 {
        let wood = world.item("wood");
        if wood >= 1 && grid.near(semantic::TABLE, 1) {
            return MAKE_WOOD_PICKAXE;
        }
        if wood >= 1 {
            let beside_table = |tile: Tile, _| {
                (-1..=1).any(|dx| {
                    (-1..=1).any(|dy| grid.at((tile.0 + dx, tile.1 + dy)) == semantic::TABLE)
                })
            };
            if let Some((Some(first), depth)) = grid.search(beside_table)
                && depth <= TABLE_WALK_LIMIT
            {
                return first;
            }
        }
        if wood >= 3 {
            let spots = [semantic::GRASS, semantic::SAND, semantic::PATH];
            return self.interact(grid, world, &spots, PLACE_TABLE);
        }
        self.interact(grid, world, &[semantic::TREE], DO)
    }

    /// Face the nearest tile whose id is in `targets` and apply `action`; explore if none is
    /// reachable in view.
    fn interact(&mut self, grid: &Grid<'_>, world: &WorldState, targets: &[u8], action: u8) -> u8 {
        match grid.search(|_, ahead| targets.contains(&grid.at(ahead))) {
            Some((None, _)) => action,
            Some((Some(first), _)) => first,
            None => self.explore(grid, world),
        }
    }

    /// Walk to the reachable tile farthest from the segment's origin, committing to it until
    /// reached or unreachable.
    fn explore(&mut self, grid: &Grid<'_>, world: &WorldState) -> u8 {
        let to_window = |(wx, wy): (i32, i32)| {
            (
                wx - world.player_x + CENTER.0,
                wy - world.player_y + CENTER.1,
            )
        };
        if let Some(target) = self.explore_target {
            let tile = to_window(target);
            if tile != CENTER
                && let Some((Some(first), _)) = grid.search(|t, _| t == tile)
            {
                return first;
            }
        }
        self.explore_target = self.pick_explore_target(grid, world);
        match self.explore_target {
            Some(target) => {
                let tile = to_window(target);
                match grid.search(|t, _| t == tile) {
                    Some((Some(first), _)) => first,
                    _ => NOOP,
                }
            }
            None => NOOP,
        }
    }

    fn pick_explore_target(&self, grid: &Grid<'_>, world: &WorldState) -> Option<(i32, i32)> {
        let n = coi_protocol::payload::SEMANTIC_SIZE as i32;
        let distances = grid.distances();
        let mut best: Option<((i64, i64), (i32, i32))> = None;
        for x in 0..n {
            for y in 0..n {
                let Some(steps) = distances[(x * n + y) as usize] else {
                    continue;
                };
                if steps == 0 {
                    continue;
                }
                let wx = world.player_x - CENTER.0 + x;
                let wy = world.player_y - CENTER.1 + y;
                let (dx, dy) = (i64::from(wx - self.origin.0), i64::from(wy - self.origin.1));
                // Farthest from the origin first, then the shortest walk.
                let key = (dx * dx + dy * dy, -i64::from(steps));
                if best.is_none_or(|(k, _)| key > k) {
                    best = Some((key, (wx, wy)));
                }
            }
        }
        best.map(|(_, target)| target)
    }
}

impl Policy for Expert {
    fn source(&self) -> ActionSource {
        ActionSource::Expert
    }

    fn needs_world_state(&self) -> bool {
        true
    }

    fn begin_episode(&mut self, _episode: u64) {
        self.instruction_id = 0;
        self.task = None;
        self.need = None;
    }

    fn act(&mut self, obs: &Observation<'_>) -> Result<Decision, PolicyError> {
        let world = obs.world.ok_or(PolicyError::NoWorldState {
            episode: obs.frame.episode,
            step: obs.frame.step,
        })?;
        if let Some((id, text)) = obs.instruction
            && id != self.instruction_id
        {
            self.instruction_id = id;
            self.set_task(Task::from_instruction(text), world);
        }
        Ok(Decision::action(self.decide(world)))
    }
}
