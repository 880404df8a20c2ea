//! The tokenizer's lighting model is Crafter's: relighting the unlit render of a world with
//! `coi_training.tiles.light` gives, pixel for pixel, what Crafter renders at every awake
//! daylight level it can reach above 0.5 (below, Crafter adds noise from the world's random
//! generator), and asleep everywhere but the player's own tile (its texture changes).

use coi_tests::python_json;

const CHECK: &str = r#"
import json
import numpy as np, crafter
from coi_training.tiles import light, to_tiles, daylight_levels, WORLD_TILES, PLAYER
env = crafter.Env(seed=11)
env.reset()
rng = np.random.default_rng(0)
for _ in range(40):
    env.step(int(rng.integers(0, 5)))
out = {"levels": 0, "awake_mismatches": 0, "asleep_mismatches_off_player": 0, "lit_differs": 0}
for d in daylight_levels():
    if d < 0.5:
        continue
    for sleeping in (False, True):
        env._player.sleeping = False
        env._world.daylight = 1.0
        base = to_tiles(env.render()[None])[0, :WORLD_TILES]
        env._player.sleeping = sleeping
        env._world.daylight = float(d)
        real = to_tiles(env.render()[None])[0, :WORLD_TILES]
        mine = light(base, float(d), sleeping)
        bad = (mine != real).any(axis=(1, 2, 3))
        if sleeping:
            bad[PLAYER] = False
            out["asleep_mismatches_off_player"] += int(bad.sum())
        else:
            out["awake_mismatches"] += int(bad.sum())
            out["levels"] += 1
            out["lit_differs"] += int(d < 0.99 and (real != base).any())
print(json.dumps(out))
"#;

#[test]
fn relighting_unlit_tiles_reproduces_crafters_render() {
    let r = python_json(CHECK, &[]);
    assert!(r["levels"].as_u64().expect("levels") > 100, "{r}");
    assert!(
        r["lit_differs"].as_u64().expect("lit") > 50,
        "lighting must actually change the frames it checks: {r}"
    );
    assert_eq!(r["awake_mismatches"], 0, "{r}");
    assert_eq!(r["asleep_mismatches_off_player"], 0, "{r}");
}
