//! The trainer's lava mask (`coi_training.semantic.lava_moves`, read from the recorded semantic
//! window) names exactly the moves that kill, checked against Crafter itself: at every step
//! of the expert's walk that passes lava, each move is stepped on a fork of the world.

use coi_env_bridge::Crafter;
use coi_expert::{Expert, ExpertConfig};
use coi_protocol::PythonEnv;
use coi_protocol::payload::actions::MOVES;
use coi_protocol::payload::{FRAME_BYTES, WorldState, semantic};
use coi_tests::{LAVA_SEEDS, python_json};
use coi_world::Rules;
use coi_world::Task;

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
    let mut pixels = Box::new([0u8; FRAME_BYTES]);
    // SAFETY: plain old data.
    let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
    let mut cases = Vec::new();
    let mut kills = 0;
    for seed in LAVA_SEEDS {
        crafter.reset(seed, &mut pixels, &mut state).expect("reset");
        let mut expert = Expert::new(ExpertConfig { survival: true });
        expert.set_task(Some(Task::Explore), &state);
        for _ in 0..400 {
            // Which steps to check comes from the Rust view; what kills comes from Crafter.
            let beside =
                (-2..=2).any(|dx| (-2..=2).any(|dy| state.around(dx, dy) == semantic::LAVA));
            if beside {
                let mut killing = Vec::new();
                for &(action, _, _) in MOVES.iter() {
                    let fork = crafter.fork().expect("fork");
                    let (mut p, mut s) = (pixels.clone(), state.clone());
                    if fork.step(action, &mut p, &mut s).expect("step").dead {
                        killing.push(action);
                    }
                }
                kills += killing.len();
                cases
                    .push(serde_json::json!({"window": state.semantic.to_vec(), "kills": killing}));
            }
            let action = expert.decide(&state);
            if crafter
                .step(action, &mut pixels, &mut state)
                .expect("step")
                .done
            {
                break;
            }
        }
    }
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
