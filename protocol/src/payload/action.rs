use iceoryx2::prelude::*;

/// Number of Crafter actions; valid action indices are `0..NUM_ACTIONS`.
pub const NUM_ACTIONS: usize = 17;

/// Crafter's action names by index (`crafter.constants.actions`, checked against it by
/// `tests/tests/actions.rs`): the one definition of the action indices.
pub const ACTION_NAMES: [&str; NUM_ACTIONS] = [
    "noop",
    "move_left",
    "move_right",
    "move_up",
    "move_down",
    "do",
    "sleep",
    "place_stone",
    "place_table",
    "place_furnace",
    "place_plant",
    "make_wood_pickaxe",
    "make_stone_pickaxe",
    "make_iron_pickaxe",
    "make_wood_sword",
    "make_stone_sword",
    "make_iron_sword",
];

/// Crafter's action indices by name (see [`ACTION_NAMES`]).
pub mod actions {
    /// Does nothing.
    pub const NOOP: u8 = 0;
    /// West (x − 1).
    pub const MOVE_LEFT: u8 = 1;
    /// East (x + 1).
    pub const MOVE_RIGHT: u8 = 2;
    /// North (y − 1, the frame's up).
    pub const MOVE_UP: u8 = 3;
    /// South (y + 1).
    pub const MOVE_DOWN: u8 = 4;
    /// Acts on the facing tile (collect, attack, drink, mine).
    pub const DO: u8 = 5;
    /// Sleeps.
    pub const SLEEP: u8 = 6;
    /// Places stone on the facing tile.
    pub const PLACE_STONE: u8 = 7;
    /// Places a table on the facing tile.
    pub const PLACE_TABLE: u8 = 8;
    /// Crafts a wood pickaxe (at a table).
    pub const MAKE_WOOD_PICKAXE: u8 = 11;

    /// The four moves as (action, dx, dy) in world tiles: x grows east, y south.
    pub const MOVES: [(u8, i32, i32); 4] = [
        (MOVE_LEFT, -1, 0),
        (MOVE_RIGHT, 1, 0),
        (MOVE_UP, 0, -1),
        (MOVE_DOWN, 0, 1),
    ];
}

/// [`Action::goal_seq`] and [`Action::goal_step`] when the policy acted without any goal.
pub const NO_GOAL: u64 = u64::MAX;

/// Which policy produced an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum ActionSource {
    /// The scripted expert (reads `WorldState`).
    Expert = 1,
    /// Uniformly random actions.
    Random = 2,
    /// A learned policy network.
    Learned = 3,
}

/// The policy's answer to one frame, published by `policy-proc` on service `coi/action`.
///
/// Size 48 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Action")]
#[repr(C)]
pub struct Action {
    /// Offset 0, `u64`. Episode of the frame this action answers.
    pub episode: u64,
    /// Offset 8, `u64`. Step of the frame this action answers; env-bridge applies it to that frame
    /// only.
    pub step: u64,
    /// Offset 16, `u64`. Sequence number of the goal the policy acted on, [`NO_GOAL`] if none.
    pub goal_seq: u64,
    /// Offset 24, `u64`. Step of the frame that goal was made from (its `Goal::source_step`),
    /// [`NO_GOAL`] if none: with the oracle, the recorder joins it to the look-ahead frame the
    /// policy acted on.
    pub goal_step: u64,
    /// Offset 32, `u64`. Time from receiving the frame to sending this action, ns.
    pub decide_ns: u64,
    /// Offset 40, `u8`. Crafter action index, `0..17`: noop, move_left, move_right, move_up,
    /// move_down, do, sleep, place_stone, place_table, place_furnace, place_plant,
    /// make_wood_pickaxe, make_stone_pickaxe, make_iron_pickaxe, make_wood_sword, make_stone_sword,
    /// make_iron_sword. env-bridge treats anything else as noop.
    pub action: u8,
    /// Offset 41, `u8`. [`ActionSource`] as its `u8` value.
    pub source: u8,
    /// Offset 42, `u8`. Bit flags: [`Action::PERTURBED`].
    pub flags: u8,
    /// Offset 43, `[u8; 5]`. Padding, always 0.
    pub reserved: [u8; 5],
}

assert_layout!(Action, size 48, align 8, {
    episode: 0,
    step: 8,
    goal_seq: 16,
    goal_step: 24,
    decide_ns: 32,
    action: 40,
    source: 41,
    flags: 42,
    reserved: 43,
});

impl Action {
    /// The action is a deliberate perturbation (data collection), not the policy's choice.
    pub const PERTURBED: u8 = 1;
}
