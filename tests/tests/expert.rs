//! The scripted expert reaches every instruction it knows, in real Crafter.

use coi_env_bridge::Crafter;
use coi_expert::{Expert, ExpertConfig};
use coi_protocol::PythonEnv;
use coi_protocol::payload::actions::MOVES;
use coi_protocol::payload::{FRAME_BYTES, WorldState};
use coi_tests::walk_past_lava;
use coi_world::Rules;
use coi_world::Task;

fn first_success(crafter: &Crafter, task: Task, seed: u64, budget: u64) -> Option<u64> {
    let mut pixels = Box::new([0u8; FRAME_BYTES]);
    // SAFETY: plain old data.
    let mut state: Box<WorldState> = unsafe { Box::new(std::mem::zeroed()) };
    crafter.reset(seed, &mut pixels, &mut state).expect("reset");
    let start = *state;
    let mut expert = Expert::new(ExpertConfig { survival: true });
    expert.set_task(Some(task), &state);
    for step in 1..=budget {
        let out = crafter
            .step(expert.decide(&state), &mut pixels, &mut state)
            .expect("step");
        if task.succeeded(&start, &state) {
            return Some(step);
        }
        if out.done {
            return None;
        }
    }
    None
}

#[test]
fn the_expert_succeeds_at_every_task_on_evaluation_rules() {
    let crafter =
        Crafter::open(&PythonEnv::locate().expect("venv"), &Rules::evaluation()).expect("crafter");
    for task in Task::ALL {
        for seed in [5000, 5001, 5002] {
            let steps = first_success(&crafter, task, seed, 200);
            assert!(steps.is_some(), "{task:?} failed on seed {seed}");
        }
    }
}

#[test]
fn the_expert_never_walks_into_lava_on_stock_rules() {
    // Stock rules: zombies, night, hunger. Dying is possible; dying in lava is not. The test
    // counts the steps with lava next to the player, so that it cannot pass without the
    // expert ever having had the chance to step in.
    let crafter =
        Crafter::open(&PythonEnv::locate().expect("venv"), &Rules::default()).expect("crafter");
    let mut beside_lava = 0;
    walk_past_lava(&crafter, 400, |_, _, state, action| {
        let lava = |(dx, dy)| state.around(dx, dy) == coi_protocol::payload::semantic::LAVA;
        beside_lava += u32::from(MOVES.iter().any(|&(_, dx, dy)| lava((dx, dy))));
        if let Some(&(_, dx, dy)) = MOVES.iter().find(|&&(a, _, _)| a == action) {
            assert!(!lava((dx, dy)), "the expert stepped toward lava");
        }
    });
    assert!(
        beside_lava >= 10,
        "lava was next to the player on {beside_lava} steps: the seeds no longer test it"
    );
}
