//! The scripted expert: breadth-first search on the privileged semantic window.
//!
//! It is the data collector and the upper bound of every evaluation. Each frame it replans
//! from scratch (creatures move): find the nearest state from which the target is in front,
//! take the first move of that path, and interact once the target is in front. Targets out of
//! view are searched for by exploring. Lava is never entered.

use coi_protocol::payload::actions::{
    DO, MAKE_WOOD_PICKAXE, MOVES, NOOP, PLACE_STONE, PLACE_TABLE, SLEEP,
};
use coi_protocol::payload::{WorldState, semantic};
use coi_world::Task;
use serde::{Deserialize, Serialize};

use crate::grid::{CENTER, Grid, Tile};

/// Walk to a known table instead of building a new one when it is at most this far.
const TABLE_WALK_LIMIT: usize = 20;
/// Below this daylight it is night: zombies spawn near the player in the dark.
const NIGHT: f32 = 0.5;
/// Above this daylight a sheltered expert digs itself out.
const DAWN: f32 = 0.6;

/// Night shelter: a two-tile pocket dug into stone, sealed behind the player.
///
/// A move always turns the player, so it can only face an open tile by stepping next to it
/// from the far side. Mining two tiles deep (Q, then R behind it) and stepping back from R to
/// Q leaves the player in Q facing the entrance P, which a placed stone then seals; zombies
/// spawn and walk only on grass, sand and path, and none of that is left inside.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shelter {
    /// Carrying out step `step` of the dig plan toward `MOVES[dir]`.
    Digging { dir: usize, step: usize },
    /// Sealed in at this world position.
    Inside { at: (i32, i32) },
}

/// Expert settings.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExpertConfig {
    /// Survival behaviour: fight adjacent zombies and skeletons, drink and eat when low, sleep
    /// when exhausted, and at night dig into stone and seal the entrance.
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
    shelter: Option<Shelter>,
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
            shelter: None,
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
            if matches!(self.shelter, Some(Shelter::Digging { .. })) {
                self.shelter = None;
            }
            return Some(first.unwrap_or(DO));
        }
        if let Some(action) = self.shelter_step(grid, world) {
            return Some(action);
        }
        let (drink, food, energy) = (
            world.item("drink"),
            world.item("food"),
            world.item("energy"),
        );
        // Top up before dusk: the night is spent sealed in, away from water and cows.
        let low = if world.daylight < 0.7 { 6 } else { 3 };
        self.need = match self.need {
            Some(Need::Drink) if drink >= 9 => None,
            Some(Need::Food) if food >= 9 => None,
            None if drink <= low => Some(Need::Drink),
            None if food <= low => Some(Need::Food),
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

    /// The next action of the night shelter, if one is under way or due.
    fn shelter_step(&mut self, grid: &Grid<'_>, world: &WorldState) -> Option<u8> {
        let here = (world.player_x, world.player_y);
        let starving = world.item("drink") == 0 || world.item("food") == 0;
        match self.shelter {
            Some(Shelter::Inside { at }) if at == here => {
                if world.daylight >= DAWN || starving {
                    // Facing the sealing stone: mine it and go on.
                    self.shelter = None;
                    return Some(DO);
                }
                return Some(if world.item("energy") < 9 {
                    SLEEP
                } else {
                    NOOP
                });
            }
            Some(Shelter::Inside { .. }) => self.shelter = None,
            Some(Shelter::Digging { dir, step }) => {
                let (forward, dx, dy) = MOVES[dir];
                let back = MOVES
                    .iter()
                    .find(|m| (m.1, m.2) == (-dx, -dy))
                    .map_or(NOOP, |m| m.0);
                let ahead = grid.at((CENTER.0 + dx, CENTER.1 + dy));
                let open = matches!(ahead, semantic::GRASS | semantic::SAND | semantic::PATH);
                let (action, ok) = match step {
                    0 | 2 => (DO, ahead == semantic::STONE),
                    1 | 3 => (forward, ahead == semantic::PATH),
                    // In R: close its far end too if it is open.
                    4 if open => (PLACE_STONE, world.item("stone") >= 1),
                    4 => (NOOP, true),
                    5 => (back, true),
                    _ => (PLACE_STONE, open && world.item("stone") >= 1),
                };
                if !ok {
                    self.shelter = None;
                    return None;
                }
                self.shelter = if step >= 6 {
                    Some(Shelter::Inside {
                        at: (world.player_x, world.player_y),
                    })
                } else {
                    Some(Shelter::Digging {
                        dir,
                        step: step + 1,
                    })
                };
                return Some(action);
            }
            None => {}
        }
        if world.daylight >= NIGHT || starving {
            return None;
        }
        if world.item("wood_pickaxe") == 0 {
            return Some(self.make_pickaxe(grid, world));
        }
        let solid = |t: Tile| {
            !matches!(
                grid.at(t),
                semantic::GRASS
                    | semantic::SAND
                    | semantic::PATH
                    | semantic::ZOMBIE
                    | semantic::SKELETON
                    | semantic::COW
                    | semantic::ARROW
                    | semantic::PLANT
                    | semantic::PLAYER
            )
        };
        let pocket = |tile: Tile, ahead: Tile| {
            let (dx, dy) = (ahead.0 - tile.0, ahead.1 - tile.1);
            let q = ahead;
            let r = (q.0 + dx, q.1 + dy);
            let sides = |t: Tile| solid((t.0 + dy, t.1 + dx)) && solid((t.0 - dy, t.1 - dx));
            grid.at(q) == semantic::STONE && grid.at(r) == semantic::STONE && sides(q) && sides(r)
        };
        match grid.search(pocket)? {
            (Some(first), _) => Some(first),
            (None, _) => {
                self.shelter = Some(Shelter::Digging {
                    dir: grid.facing(),
                    step: 0,
                });
                self.shelter_step(grid, world)
            }
        }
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

impl Expert {
    /// Forgets the instruction and what it was doing: called on every episode's first frame.
    pub fn begin_episode(&mut self) {
        self.instruction_id = 0;
        self.task = None;
        self.need = None;
        self.shelter = None;
    }

    /// Takes up `instruction` (id, text) when it is new: the task its text names, measured from
    /// where the player stands now.
    pub fn follow(&mut self, instruction: Option<(u32, &str)>, world: &WorldState) {
        if let Some((id, text)) = instruction
            && id != self.instruction_id
        {
            self.instruction_id = id;
            self.set_task(Task::from_instruction(text), world);
        }
    }
}
