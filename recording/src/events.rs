//! Events: each step where an achievement counter or an inventory item increased.

use std::sync::LazyLock;

use coi_protocol::payload::{ACHIEVEMENTS, INVENTORY_ITEMS};

/// Names of all event kinds: the 22 achievements (`collect_wood`, ...), then `gain_<item>` for
/// each of the 16 inventory items (`gain_wood`, `gain_health`, ...), then [`EXPLORE`]. An
/// event's kind is an index into this list. The recorder writes the counter events; `explore`
/// has no counter in Crafter and is derived from positions by [`explore_milestones`].
pub static EVENT_NAMES: LazyLock<Vec<String>> = LazyLock::new(|| {
    ACHIEVEMENTS
        .iter()
        .map(|a| a.to_string())
        .chain(INVENTORY_ITEMS.iter().map(|i| format!("gain_{i}")))
        .chain([EXPLORE.to_string()])
        .collect()
});

/// The manually defined event of the paper's kind ("Go explore"): see [`explore_milestones`].
pub const EXPLORE: &str = "explore";

/// Tiles between two `explore` milestones.
pub const EXPLORE_MILESTONE: u32 = 5;

/// Kind index of [`EXPLORE`].
pub fn explore_kind() -> u8 {
    (ACHIEVEMENTS.len() + INVENTORY_ITEMS.len()) as u8
}

/// The `explore` events of one episode. A *segment* is a maximal run of steps under the same
/// instruction id. Within a segment starting at step s, an event fires at the first step t
/// whose straight-line distance |pos_t - pos_s| (in tiles) reaches the next multiple of
/// [`EXPLORE_MILESTONE`] (5, 10, 15, ...); `amount` is the number of milestones passed at
/// once (1 when walking). Milestones restart at every segment, so moving away from where an
/// instruction began is what counts, wherever the episode started.
pub fn explore_milestones(player_pos: &[[i32; 2]], instruction_id: &[u32]) -> Vec<Event> {
    let mut events = Vec::new();
    let mut start = 0;
    let mut passed = 0u32;
    for t in 0..player_pos.len().min(instruction_id.len()) {
        if instruction_id[t] != instruction_id[start] {
            start = t;
            passed = 0;
        }
        let [dx, dy] = [0, 1].map(|i| f64::from(player_pos[t][i] - player_pos[start][i]));
        let reached = ((dx * dx + dy * dy).sqrt() / f64::from(EXPLORE_MILESTONE)) as u32;
        if reached > passed {
            events.push(Event {
                step: t as u64,
                kind: explore_kind(),
                amount: reached - passed,
            });
            passed = reached;
        }
    }
    events
}

/// One event: at `step` the counter of kind `kind` rose by `amount`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Event {
    /// Step of the frame that first shows the increase.
    pub step: u64,
    /// Index into [`EVENT_NAMES`].
    pub kind: u8,
    /// By how much it rose.
    pub amount: u32,
}

impl Event {
    /// The event's name.
    pub fn name(&self) -> &'static str {
        EVENT_NAMES[self.kind as usize].as_str()
    }
}

/// Events between two consecutive steps' counters, in [`EVENT_NAMES`] order.
pub fn detect_events(
    step: u64,
    before: (&[u8; 16], &[u32; 22]),
    after: (&[u8; 16], &[u32; 22]),
) -> Vec<Event> {
    let (inv0, ach0) = before;
    let (inv1, ach1) = after;
    let achievements = (0..ACHIEVEMENTS.len())
        .filter(|&i| ach1[i] > ach0[i])
        .map(|i| Event {
            step,
            kind: i as u8,
            amount: ach1[i] - ach0[i],
        });
    let items = (0..INVENTORY_ITEMS.len())
        .filter(|&i| inv1[i] > inv0[i])
        .map(|i| Event {
            step,
            kind: (ACHIEVEMENTS.len() + i) as u8,
            amount: u32::from(inv1[i] - inv0[i]),
        });
    achievements.chain(items).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_index_the_names() {
        assert_eq!(EVENT_NAMES.len(), 39);
        assert_eq!(EVENT_NAMES[usize::from(explore_kind())], EXPLORE);
        assert_eq!(EVENT_NAMES[6], "collect_wood");
        assert_eq!(EVENT_NAMES[22], "gain_health");
        assert_eq!(EVENT_NAMES[27], "gain_wood");
    }

    #[test]
    fn detects_increases_only() {
        let inv0 = [9, 9, 9, 9, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0];
        let mut inv1 = inv0;
        inv1[5] = 2; // wood +1
        inv1[0] = 8; // health -1: no event
        let ach0 = [0u32; 22];
        let mut ach1 = ach0;
        ach1[6] = 1; // collect_wood
        let events = detect_events(4, (&inv0, &ach0), (&inv1, &ach1));
        let names: Vec<_> = events.iter().map(Event::name).collect();
        assert_eq!(names, ["collect_wood", "gain_wood"]);
        assert!(events.iter().all(|e| e.step == 4 && e.amount == 1));
    }

    #[test]
    fn explore_fires_at_each_milestone_and_restarts_with_the_segment() {
        // Walk right 12 tiles under instruction 1, back 3, then 6 more under instruction 2.
        let mut pos = Vec::new();
        let mut ids = Vec::new();
        for x in 0..=12 {
            pos.push([x, 0]);
            ids.push(1);
        }
        for x in (9..12).rev() {
            pos.push([x, 0]);
            ids.push(1);
        }
        for x in 10..=15 {
            pos.push([x, 0]);
            ids.push(2);
        }
        let events = explore_milestones(&pos, &ids);
        let steps: Vec<u64> = events.iter().map(|e| e.step).collect();
        // 5 and 10 tiles at steps 5 and 10; walking back passes none; segment 2 starts at
        // step 16 (x = 10) and reaches 5 tiles at x = 15, step 21.
        assert_eq!(steps, [5, 10, 21]);
        assert!(events.iter().all(|e| e.amount == 1 && e.name() == EXPLORE));
    }
}
