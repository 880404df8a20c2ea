//! The trainer's lava mask (`coi_training.semantic.lava_moves`, read from the recorded semantic
//! window) names exactly the moves that kill, checked against Crafter itself: at every step
//! of the expert's walk that passes lava, each move is stepped on a fork of the world.

use coi_env_bridge::Crafter;
use coi_protocol::PythonEnv;
use coi_protocol::payload::actions::MOVES;
use coi_protocol::payload::semantic;
use coi_tests::{python_json, walk_past_lava};
use coi_world::Rules;

const CHECK: &str = r#"
import json, sys
import numpy as np
from coi_training.semantic import lava_moves
cases = json.load(open(sys.argv[1]))
windows = np.array([c["window"] for c in cases], dtype=np.uint8).reshape(-1, 64, 64)
mask = lava_moves(windows)
wrong = [i for i, c in enumerate(cases) if sorted(np.flatnonzero(mask[i]).tolist()) != sorted(c["kills"])]
print(json.dumps({"cases": len(cases), "wrong": wrong, "flagged": int(mask.sum())}))
"#;

#[test]
fn the_lava_mask_names_the_moves_that_kill() {
    // Evaluation rules: nothing but lava can kill within one step.
    let crafter =
        Crafter::open(&PythonEnv::locate().expect("venv"), &Rules::evaluation()).expect("crafter");
    let mut cases = Vec::new();
    let mut kills = 0;
    walk_past_lava(&crafter, 400, |crafter, pixels, state, _| {
        // Which steps to check comes from the Rust view; what kills comes from Crafter.
        let beside = (-2..=2).any(|dx| (-2..=2).any(|dy| state.around(dx, dy) == semantic::LAVA));
        if !beside {
            return;
        }
        let mut killing = Vec::new();
        for &(action, _, _) in MOVES.iter() {
            let fork = crafter.fork().expect("fork");
            let (mut p, mut s) = (Box::new(*pixels), Box::new(*state));
            if fork.step(action, &mut p, &mut s).expect("step").dead {
                killing.push(action);
            }
        }
        kills += killing.len();
        cases.push(serde_json::json!({"window": state.semantic.to_vec(), "kills": killing}));
    });
    assert!(
        kills >= 10,
        "{} steps near lava, {kills} killing moves: the seeds no longer test it",
        cases.len()
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("cases.json");
    std::fs::write(&file, serde_json::to_vec(&cases).expect("json")).expect("write");
    let out = python_json(CHECK, &[&file]);
    assert_eq!(out["cases"], cases.len());
    assert_eq!(out["wrong"], serde_json::json!([]), "{out}");
    assert_eq!(out["flagged"], kills);
}
