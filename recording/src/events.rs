//! Events: each step where an achievement counter or an inventory item increased.

use std::sync::LazyLock;

use coi_protocol::payload::{ACHIEVEMENTS, INVENTORY_ITEMS};

/// Names of all event kinds: the 22 achievements (`collect_wood`, ...), then `gain_<item>` for
/// each of the 16 inventory items (`gain_wood`, `gain_health`, ...). An event's kind is an
/// index into this list.
pub static EVENT_NAMES: LazyLock<Vec<String>> = LazyLock::new(|| {
    ACHIEVEMENTS
        .iter()
        .map(|a| a.to_string())
        .chain(INVENTORY_ITEMS.iter().map(|i| format!("gain_{i}")))
        .collect()
});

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
        assert_eq!(EVENT_NAMES.len(), 38);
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
}
