use iceoryx2::prelude::*;

/// Side of the square semantic window in tiles.
pub const SEMANTIC_SIZE: usize = 64;

/// Inventory items in the order of [`WorldState::inventory`] (Crafter's `data.yaml` order).
pub const INVENTORY_ITEMS: [&str; 16] = [
    "health",
    "food",
    "drink",
    "energy",
    "sapling",
    "wood",
    "stone",
    "coal",
    "iron",
    "diamond",
    "wood_pickaxe",
    "stone_pickaxe",
    "iron_pickaxe",
    "wood_sword",
    "stone_sword",
    "iron_sword",
];

/// Achievement counters in the order of [`WorldState::achievements`] (Crafter's order).
pub const ACHIEVEMENTS: [&str; 22] = [
    "collect_coal",
    "collect_diamond",
    "collect_drink",
    "collect_iron",
    "collect_sapling",
    "collect_stone",
    "collect_wood",
    "defeat_skeleton",
    "defeat_zombie",
    "eat_cow",
    "eat_plant",
    "make_iron_pickaxe",
    "make_iron_sword",
    "make_stone_pickaxe",
    "make_stone_sword",
    "make_wood_pickaxe",
    "make_wood_sword",
    "place_furnace",
    "place_plant",
    "place_stone",
    "place_table",
    "wake_up",
];

/// Semantic ids of [`WorldState::semantic`] (Crafter's `SemanticView` ids).
pub mod semantic {
    /// Outside the world.
    pub const NONE: u8 = 0;
    /// Water (drinkable, not walkable).
    pub const WATER: u8 = 1;
    /// Grass (walkable; saplings, cows and zombies live here).
    pub const GRASS: u8 = 2;
    /// Stone (minable with a wood pickaxe).
    pub const STONE: u8 = 3;
    /// Path (walkable; what mined stone leaves).
    pub const PATH: u8 = 4;
    /// Sand (walkable).
    pub const SAND: u8 = 5;
    /// Tree (gives wood).
    pub const TREE: u8 = 6;
    /// Lava (deadly when walked into).
    pub const LAVA: u8 = 7;
    /// Coal.
    pub const COAL: u8 = 8;
    /// Iron.
    pub const IRON: u8 = 9;
    /// Diamond.
    pub const DIAMOND: u8 = 10;
    /// Crafting table.
    pub const TABLE: u8 = 11;
    /// Furnace.
    pub const FURNACE: u8 = 12;
    /// The player.
    pub const PLAYER: u8 = 13;
    /// Cow.
    pub const COW: u8 = 14;
    /// Zombie.
    pub const ZOMBIE: u8 = 15;
    /// Skeleton.
    pub const SKELETON: u8 = 16;
    /// Arrow.
    pub const ARROW: u8 = 17;
    /// Plant (a placed sapling).
    pub const PLANT: u8 = 18;
}

/// Privileged Crafter state for the same step as the [`super::Frame`] with equal
/// `episode`/`step`, published by `env-bridge` on service `coi/world_state`. Only the scripted
/// expert, metrics and the recorder read it; learned policies never do.
///
/// Size 4,240 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::WorldState")]
#[repr(C)]
pub struct WorldState {
    /// Offset 0, `u64`. Episode, as in the frame.
    pub episode: u64,
    /// Offset 8, `u64`. Step, as in the frame.
    pub step: u64,
    /// Offset 16, `i32`. Player position in world tiles, x (0 = west edge).
    pub player_x: i32,
    /// Offset 20, `i32`. Player position in world tiles, y (0 = north edge; the frame's "up").
    pub player_y: i32,
    /// Offset 24, `u32`. World width in tiles.
    pub world_width: u32,
    /// Offset 28, `u32`. World height in tiles.
    pub world_height: u32,
    /// Offset 32, `f32`. Daylight in `0.0..=1.0` (1 = full day).
    pub daylight: f32,
    /// Offset 36, `i8`. Facing direction x, one of -1, 0, 1.
    pub facing_x: i8,
    /// Offset 37, `i8`. Facing direction y, one of -1, 0, 1 (exactly one of the two is non-zero).
    pub facing_y: i8,
    /// Offset 38, `u8`. 1 while the player sleeps.
    pub sleeping: u8,
    /// Offset 39, `u8`. 1 when the player died this step.
    pub dead: u8,
    /// Offset 40, `[u8; 16]`. Inventory counts, 0..=9, in [`INVENTORY_ITEMS`] order.
    pub inventory: [u8; 16],
    /// Offset 56, `[u32; 22]`. Achievement counters (they keep counting past the inventory cap), in
    /// [`ACHIEVEMENTS`] order.
    pub achievements: [u32; 22],
    /// Offset 144, `[u8; 4096]`. Semantic window centred on the player, indexed `[x][y]`
    /// (`semantic[x * 64 + y]`): entry `(x, y)` is world tile `(player_x - 32 + x, player_y - 32 +
    /// y)`, the player at `(32, 32)`; tiles outside the world are [`semantic::NONE`]. Ids in
    /// [`semantic`]; creatures are drawn over their tile's material.
    pub semantic: [u8; SEMANTIC_SIZE * SEMANTIC_SIZE],
}

assert_layout!(WorldState, size 4_240, align 8, {
    episode: 0,
    step: 8,
    player_x: 16,
    player_y: 20,
    world_width: 24,
    world_height: 28,
    daylight: 32,
    facing_x: 36,
    facing_y: 37,
    sleeping: 38,
    dead: 39,
    inventory: 40,
    achievements: 56,
    semantic: 144,
});

impl WorldState {
    /// Semantic id at window offset `(dx, dy)` from the player, [`semantic::NONE`] outside.
    pub fn around(&self, dx: i32, dy: i32) -> u8 {
        let x = dx + (SEMANTIC_SIZE as i32) / 2;
        let y = dy + (SEMANTIC_SIZE as i32) / 2;
        if !(0..SEMANTIC_SIZE as i32).contains(&x) || !(0..SEMANTIC_SIZE as i32).contains(&y) {
            return semantic::NONE;
        }
        self.semantic[x as usize * SEMANTIC_SIZE + y as usize]
    }

    /// Inventory count of `item` (a name of [`INVENTORY_ITEMS`]); 0 for unknown names.
    pub fn item(&self, item: &str) -> u8 {
        INVENTORY_ITEMS
            .iter()
            .position(|n| *n == item)
            .map_or(0, |i| self.inventory[i])
    }

    /// Counter of `achievement` (a name of [`ACHIEVEMENTS`]); 0 for unknown names.
    pub fn achievement(&self, achievement: &str) -> u32 {
        ACHIEVEMENTS
            .iter()
            .position(|n| *n == achievement)
            .map_or(0, |i| self.achievements[i])
    }
}

impl coi_world::WorldView for WorldState {
    fn achievement(&self, name: &str) -> u32 {
        WorldState::achievement(self, name)
    }

    fn player(&self) -> (i32, i32) {
        (self.player_x, self.player_y)
    }
}
