//! The action indices every crate uses (`coi_protocol::payload::ACTION_NAMES` and `actions`)
//! are Crafter's own.

use coi_protocol::payload::{ACTION_NAMES, actions};
use coi_tests::python_json;

#[test]
fn the_action_indices_are_crafters() {
    let crafter: Vec<String> = serde_json::from_value(python_json(
        "import json, crafter.constants as c\nprint(json.dumps(list(c.actions)))",
        &[],
    ))
    .expect("a list of names");
    assert_eq!(crafter, ACTION_NAMES);
    let named = [
        (actions::NOOP, "noop"),
        (actions::MOVE_LEFT, "move_left"),
        (actions::MOVE_RIGHT, "move_right"),
        (actions::MOVE_UP, "move_up"),
        (actions::MOVE_DOWN, "move_down"),
        (actions::DO, "do"),
        (actions::SLEEP, "sleep"),
        (actions::PLACE_STONE, "place_stone"),
        (actions::PLACE_TABLE, "place_table"),
        (actions::MAKE_WOOD_PICKAXE, "make_wood_pickaxe"),
    ];
    for (index, name) in named {
        assert_eq!(ACTION_NAMES[usize::from(index)], name);
    }
}
