//! Frames drawn in Rust are Crafter's own, pixel for pixel: two worlds of the same seeds take
//! the same actions, one drawn by `Env.render` (numpy, Pillow) and one by `render::Renderer`,
//! under every rule set (day and night, sleeping, creatures, a full inventory, large worlds).
//! Their world states must stay equal too: Rust's path still draws the night noise from the
//! world's random stream exactly where Crafter's render does.

use std::collections::BTreeMap;

use coi_env_bridge::Crafter;
use coi_protocol::PythonEnv;
use coi_protocol::config::Render;
use coi_protocol::payload::{FRAME_BYTES, INVENTORY_ITEMS, SEMANTIC_SIZE, WorldState, semantic};
use coi_world::Rules;

/// A world state on the heap, all zero.
fn blank_state() -> Box<WorldState> {
    // SAFETY: WorldState is plain old data: all-zero bytes are valid.
    unsafe { Box::new(std::mem::zeroed()) }
}

/// What the run met, so that a pass means something.
#[derive(Debug, Default)]
struct Seen {
    frames: u64,
    night: u64,
    dusk: u64,
    sleeping: u64,
    creatures: u64,
    episodes: u64,
}

/// Creatures other than the player (ids from the cow on) in the 9×7 local view.
fn creatures_in_view(state: &WorldState) -> bool {
    (-4..=4).any(|dx| (-3..=3).any(|dy| state.around(dx, dy) >= semantic::COW))
}

fn play(rules: &Rules, seed: u64, steps: u64) -> Seen {
    let python = PythonEnv::locate().expect("the project venv (./setup.sh)");
    let rust = Crafter::open_with(&python, rules, Render::Rust).expect("crafter, Rust render");
    let stock = Crafter::open_with(&python, rules, Render::Crafter).expect("crafter, its render");
    assert_eq!(
        (rust.render(), stock.render()),
        (Render::Rust, Render::Crafter)
    );
    let (mut a, mut b) = (Box::new([0u8; FRAME_BYTES]), Box::new([0u8; FRAME_BYTES]));
    let (mut sa, mut sb) = (blank_state(), blank_state());
    let mut seen = Seen::default();
    let mut episode_seed = seed;
    rust.reset(episode_seed, &mut a, &mut sa).expect("reset");
    stock.reset(episode_seed, &mut b, &mut sb).expect("reset");
    let mut rng = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    for step in 0..steps {
        compare(&a[..], &b[..], &sa, &sb, step);
        seen.frames += 1;
        seen.night += u64::from(sa.daylight < 0.5);
        seen.dusk += u64::from((0.5..1.0).contains(&sa.daylight));
        seen.sleeping += u64::from(sa.sleeping != 0);
        seen.creatures += u64::from(creatures_in_view(&sa));
        // xorshift; sleep often, so that a tired player falls asleep.
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let action = if rng.is_multiple_of(5) {
            6
        } else {
            (rng >> 8) % 17
        } as u8;
        let ra = rust.step(action, &mut a, &mut sa).expect("step");
        let rb = stock.step(action, &mut b, &mut sb).expect("step");
        assert_eq!(ra, rb, "step {step}: the worlds' outcomes differ");
        if ra.done {
            compare(&a[..], &b[..], &sa, &sb, step + 1);
            seen.episodes += 1;
            episode_seed += 1;
            rust.reset(episode_seed, &mut a, &mut sa).expect("reset");
            stock.reset(episode_seed, &mut b, &mut sb).expect("reset");
        }
    }
    seen
}

fn compare(a: &[u8], b: &[u8], sa: &WorldState, sb: &WorldState, step: u64) {
    let differ = a.iter().zip(b).filter(|(x, y)| x != y).count();
    if let Some(first) = a.iter().zip(b).position(|(x, y)| x != y) {
        let (y, x, c) = (first / 192, first / 3 % 64, first % 3);
        panic!(
            "step {step}: {differ} bytes differ; first at row {y}, column {x}, channel {c}: \
             Rust {} vs Crafter {} (daylight {}, sleeping {})",
            a[first], b[first], sa.daylight, sa.sleeping
        );
    }
    assert_eq!(
        (
            sa.player_x,
            sa.player_y,
            sa.inventory,
            sa.daylight.to_bits()
        ),
        (
            sb.player_x,
            sb.player_y,
            sb.inventory,
            sb.daylight.to_bits()
        ),
        "step {step}: the worlds went apart"
    );
    assert!(
        sa.semantic[..SEMANTIC_SIZE * SEMANTIC_SIZE]
            == sb.semantic[..SEMANTIC_SIZE * SEMANTIC_SIZE],
        "step {step}: the worlds' maps went apart"
    );
}

#[test]
fn stock_rules_day_night_sleep_and_creatures() {
    // Ten day cycles (300 steps each), hunger and fatigue on: nights, dusk, sleep, zombies.
    let rules = Rules {
        episode_length: 0,
        ..Rules::default()
    };
    let seen = play(&rules, 11, 3000);
    assert!(seen.night > 100, "too few night frames: {seen:?}");
    assert!(seen.dusk > 100, "too few dusk frames: {seen:?}");
    assert!(seen.sleeping > 20, "too few sleeping frames: {seen:?}");
    assert!(seen.creatures > 100, "too few creatures in view: {seen:?}");
}

#[test]
fn evaluation_rules_with_a_full_inventory() {
    // Constant daylight (Rust skips the light) and every count 1..=9 on the inventory.
    // Every item but the four vitals (which already show).
    let items = &INVENTORY_ITEMS[4..];
    let start_inventory: BTreeMap<String, u8> = items
        .iter()
        .zip((1..=9).cycle())
        .map(|(k, n)| (k.to_string(), n))
        .collect();
    let rules = Rules {
        start_inventory,
        episode_length: 500,
        ..Rules::evaluation()
    };
    let seen = play(&rules, 5, 2000);
    assert!(seen.episodes >= 3, "episodes did not restart: {seen:?}");
    assert!(seen.creatures > 100, "too few cows in view: {seen:?}");
}

#[test]
fn large_worlds_with_night() {
    let rules = Rules {
        world_size: [256, 256],
        constant_daylight: false,
        episode_length: 0,
        ..Rules::evaluation()
    };
    let seen = play(&rules, 3, 2000);
    assert!(seen.night > 100, "too few night frames: {seen:?}");
}
