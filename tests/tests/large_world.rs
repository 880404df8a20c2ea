//! Large worlds (coi's explore task) go through coi_large_world.py's paths: the same world,
//! step for step, as stock Crafter's code makes it, forks included.

use std::path::Path;

use coi_tests::python_json;

/// Two bridges on the same seed, one on the stock paths and one on the large-world ones: the
/// generated world, then every frame and state of a random walk (with forks stepped on the
/// way), then the objects, materials, random generator and chunk order at the end.
const SCRIPT: &str = r#"
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import coi_crafter

def world(b):
    w = b.env._world
    objs = [(type(o).__name__, int(o.pos[0]), int(o.pos[1]), o.health, o.removed)
            for o in w._objects if o]
    state = w.random.get_state()
    return objs, w._mat_map.tobytes(), state[1].tobytes(), state[2], list(w._chunks)

def same_state(a, b):
    return all(np.array_equal(p, q) for p, q in zip(a.state(), b.state()))

def compare(side, seed, peaceful, steps):
    rules = dict(area=(side, side), length=0, peaceful=peaceful, survival_loss=not peaceful,
                 constant_daylight=peaceful, start_inventory={})
    stock = coi_crafter.Bridge(**rules, large_world=False)
    fast = coi_crafter.Bridge(**rules, large_world=True)
    out = {"large": fast.large and not stock.large,
           "first_frame": bool(np.array_equal(stock.reset(seed), fast.reset(seed))),
           "generated": world(stock) == world(fast), "diverged_at": None}
    walk = np.random.RandomState(seed)
    for i in range(steps):
        action = int(walk.randint(0, 17)) if walk.uniform() < 0.5 else int(walk.randint(1, 5))
        a, b = stock.step(action), fast.step(action)
        if not (np.array_equal(a[0], b[0]) and a[1:] == b[1:] and same_state(stock, fast)):
            out["diverged_at"] = i
            break
        if i % 60 == 59:
            before = world(fast)
            fa, fb = stock.fork(), fast.fork()
            for _ in range(12):
                fa.step(3)
                fb.step(3)
            if not (same_state(fa, fb) and world(fa) == world(fb)):
                out["diverged_at"] = f"fork at {i}"
                break
            # The large-world fork shares untouched objects with its origin: the origin's
            # objects, chunks and random state are as they were before the rollout.
            if world(fast) != before:
                out["diverged_at"] = f"the fork at {i} changed its origin"
                break
    out["end"] = world(stock) == world(fast)
    # A fork whose origin stepped since refuses to go on (its clones would be of another step).
    late = fast.fork()
    fast.step(0)
    try:
        late.step(3)
        out["late_fork_refused"] = False
    except RuntimeError:
        out["late_fork_refused"] = True
    out["objects"] = len(world(stock)[0])
    return out

print(json.dumps([compare(256, 11, True, 400), compare(256, 12, False, 400)]))
"#;

#[test]
fn large_world_paths_play_exactly_as_stock_crafter() {
    let python_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../env-bridge/python");
    let results = python_json(SCRIPT, &[&python_dir]);
    for (rules, r) in ["peaceful", "stock"]
        .iter()
        .zip(results.as_array().expect("a list"))
    {
        assert_eq!(r["large"], true, "{rules}: {r}");
        assert_eq!(r["first_frame"], true, "{rules}: {r}");
        assert_eq!(
            r["generated"], true,
            "{rules}: the generated worlds differ: {r}"
        );
        assert!(r["diverged_at"].is_null(), "{rules}: {r}");
        assert_eq!(r["end"], true, "{rules}: {r}");
        assert_eq!(r["late_fork_refused"], true, "{rules}: {r}");
        assert!(r["objects"].as_u64().expect("count") > 100, "{rules}: {r}");
    }
}
