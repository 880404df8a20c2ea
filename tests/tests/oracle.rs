//! The oracle's look-ahead (env-bridge forks the Crafter world and lets the expert play the
//! copy): its frame is what an independent expert rollout from the same state reaches, and
//! the world it was forked from is left as it was.

use coi_env_bridge::Crafter;
use coi_env_bridge::oracle::{look_ahead, oracle_expert};
use coi_expert::Expert;
use coi_policy::{Observation, Policy};
use coi_protocol::PythonEnv;
use coi_protocol::payload::{FRAME_BYTES, Frame, WorldState};
use coi_world::Rules;

const SEED: u64 = 4321;
const PREFIX: u64 = 37;
const HORIZON: u64 = 25;
const INSTRUCTION: (u32, &str) = (1, "collect wood");

/// A frame and world state on the heap, all zero.
fn blank() -> (Box<Frame>, Box<WorldState>) {
    // SAFETY: Frame and WorldState are plain old data: all-zero bytes are valid.
    unsafe { (Box::new(std::mem::zeroed()), Box::new(std::mem::zeroed())) }
}

fn expert_action(expert: &mut Expert, frame: &Frame, state: &WorldState) -> u8 {
    let obs = Observation {
        frame,
        world: Some(state),
        goal: None,
        instruction: Some(INSTRUCTION),
    };
    expert.act(&obs).expect("the expert acts").action
}

/// Resets `crafter` to `SEED` and plays `actions`, leaving `frame`/`state` at the last step.
fn replay(crafter: &Crafter, actions: &[u8], frame: &mut Frame, state: &mut WorldState) {
    crafter
        .reset(SEED, &mut frame.pixels, state)
        .expect("reset");
    frame.step = 0;
    for &a in actions {
        let out = crafter.step(a, &mut frame.pixels, state).expect("step");
        assert!(!out.done, "the episode ended during the replay");
        frame.step += 1;
    }
}

#[test]
fn the_look_ahead_is_an_independent_expert_rollout_and_leaves_the_world_alone() {
    // Stock rules: zombies and cows move by the world's random generator, so a copy that
    // shared it (or anything else) with the original would show in the original's future.
    let stock = Rules {
        episode_length: 0,
        ..Rules::default()
    };
    check(&stock);
}

#[test]
fn so_it_is_in_a_large_world() {
    // Large worlds fork through coi_large_world's clones instead of a deepcopy.
    check(&Rules {
        episode_length: 0,
        world_size: [256, 256],
        ..Rules::default()
    });
}

fn check(rules: &Rules) {
    let python = PythonEnv::locate().expect("the project venv (./setup.sh)");
    let main = Crafter::open(&python, rules).expect("crafter");
    let (mut frame, mut state) = blank();
    // Some steps in, so the saved state is not the freshly generated world.
    let mut prefix = Vec::new();
    main.reset(SEED, &mut frame.pixels, &mut state)
        .expect("reset");
    let mut walker = oracle_expert();
    for _ in 0..PREFIX {
        let a = expert_action(&mut walker, &frame, &state);
        prefix.push(a);
        assert!(
            !main
                .step(a, &mut frame.pixels, &mut state)
                .expect("step")
                .done
        );
        frame.step += 1;
    }

    let mut oracle_frame = Box::new([0u8; FRAME_BYTES]);
    let steps = look_ahead(
        &main,
        &mut oracle_expert(),
        &frame,
        &state,
        Some(INSTRUCTION),
        HORIZON,
        &mut oracle_frame,
    )
    .expect("look ahead");
    assert_eq!(steps, HORIZON, "the copy's episode cannot have ended");

    // The same state rebuilt from scratch in another world (seed + actions reproduce it),
    // and a fresh expert playing it for the horizon.
    let other = Crafter::open(&python, rules).expect("crafter");
    let (mut rframe, mut rstate) = blank();
    replay(&other, &prefix, &mut rframe, &mut rstate);
    assert_eq!(
        rframe.pixels, frame.pixels,
        "the replay does not reach the saved state"
    );
    let mut expert = oracle_expert();
    let mut rollout = Vec::new();
    for _ in 0..HORIZON {
        let a = expert_action(&mut expert, &rframe, &rstate);
        rollout.push(a);
        other
            .step(a, &mut rframe.pixels, &mut rstate)
            .expect("step");
        rframe.step += 1;
    }
    assert!(
        rollout.iter().any(|&a| a != 0),
        "the expert stood still: the comparison says nothing"
    );
    assert!(
        oracle_frame[..] == rframe.pixels[..],
        "the oracle's frame is not where the expert gets from the same state"
    );
    assert!(
        oracle_frame[..] != frame.pixels[..],
        "the look-ahead frame is the frame it started from"
    );

    // The original still stands at the saved state: the rollout's actions take it exactly
    // where they took the rebuilt world, step by step.
    let (mut cframe, mut cstate) = blank();
    replay(&other, &prefix, &mut cframe, &mut cstate);
    for (i, &a) in rollout.iter().enumerate() {
        main.step(a, &mut frame.pixels, &mut state).expect("step");
        other
            .step(a, &mut cframe.pixels, &mut cstate)
            .expect("step");
        assert!(
            frame.pixels[..] == cframe.pixels[..]
                && (state.player_x, state.player_y) == (cstate.player_x, cstate.player_y)
                && state.semantic[..] == cstate.semantic[..]
                && state.inventory == cstate.inventory,
            "the original world changed under the look-ahead (differs {} steps after it)",
            i + 1
        );
    }
    assert!(oracle_frame[..] == frame.pixels[..]);
    // And its future beyond the horizon, where the random generator has been drawn from.
    for _ in 0..30 {
        main.step(0, &mut frame.pixels, &mut state).expect("step");
        other
            .step(0, &mut cframe.pixels, &mut cstate)
            .expect("step");
    }
    assert!(
        frame.pixels[..] == cframe.pixels[..] && state.semantic[..] == cstate.semantic[..],
        "the original world's random course changed under the look-ahead"
    );
}
