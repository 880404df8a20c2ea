//! The rules an episode runs under. Crafter has none of these switches; the bridge adds them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// World rules. `Default` is stock Crafter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rules {
    /// No zombies, skeletons or arrows: none spawn, and any the world generator placed are
    /// removed, so nothing hostile can deal damage.
    pub peaceful: bool,
    /// Hunger, thirst and fatigue accumulate as in stock Crafter. `false` keeps food, drink
    /// and energy where they are.
    pub survival_loss: bool,
    /// Daylight is fixed at 1.0 (no night, no darkness noise).
    pub constant_daylight: bool,
    /// Items the player starts with, by Crafter name (e.g. `wood_pickaxe = 1`), 0..=9.
    pub start_inventory: BTreeMap<String, u8>,
    /// World size in tiles `[width, height]`; the player spawns in the centre. Stock is
    /// 64×64, which caps exploration at about 45 tiles from spawn. From 256×256 on, the world
    /// is generated and stepped through `python/coi_large_world.py` (the same world and play,
    /// at a cost that does not grow with the area).
    pub world_size: [u32; 2],
    /// Steps after which an episode ends (Crafter's `length`); 0 = never.
    pub episode_length: u32,
}

impl Default for Rules {
    fn default() -> Self {
        Self {
            peaceful: false,
            survival_loss: true,
            constant_daylight: false,
            start_inventory: BTreeMap::new(),
            world_size: [64, 64],
            episode_length: 10_000,
        }
    }
}

impl Rules {
    /// The paper's evaluation rules: peaceful, no survival loss, constant daylight.
    pub fn evaluation() -> Self {
        Self {
            peaceful: true,
            survival_loss: false,
            constant_daylight: true,
            ..Self::default()
        }
    }
}
