//! `coi collect` → `coi drift` → readers, on a small collection: determinism, resume after a
//! kill, splits, event detection, drift bounds, held-out phrasings, damaged files, and the
//! Python reader agreeing with the Rust one.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use coi_dataset::drift::Triplet;
use coi_dataset::index::{SplitsFile, episode_events, read_json};
use coi_dataset::{Dataset, EVALUATION_SEEDS, Split, Variant};
use coi_recording::{EVENT_NAMES, Episode, list_episodes};
use coi_tests::{bin_dir, pipeline_lock, python_json};
use coi_world::Phrasings;

const COLLECT: [&str; 10] = [
    "--frames",
    "1200",
    "--min-seeds",
    "6",
    "--episode-length",
    "100",
    "--block-episodes",
    "2",
    "--master-seed",
    "4",
];

fn coi(args: &[&str], extra: &[&Path]) -> Output {
    let mut cmd = Command::new(bin_dir().join("coi"));
    cmd.args(args).args(extra).stdin(Stdio::null());
    cmd.output().expect("starting coi")
}

fn ok(out: &Output) {
    assert!(
        out.status.success(),
        "coi failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn collect(dir: &Path) -> Output {
    let mut args = vec!["collect", "--jobs", "2", "--out"];
    let dir_s = dir.to_str().expect("utf-8 path");
    args.push(dir_s);
    args.extend(COLLECT);
    coi(&args, &[])
}

/// Every recorded array of every episode, by episode folder name.
fn recorded(root: &Path) -> Vec<(String, Vec<u8>)> {
    list_episodes(&root.join("blocks"))
        .into_iter()
        .map(|d| {
            let e = Episode::load(&d).expect("episode");
            let name = d
                .strip_prefix(root)
                .expect("under root")
                .display()
                .to_string();
            let mut bytes = Vec::new();
            bytes.extend(e.frame.iter());
            bytes.extend(e.action.iter().flat_map(|a| a.to_le_bytes()));
            bytes.extend(e.perturbed.iter());
            bytes.extend(e.instruction_id.iter().flat_map(|a| a.to_le_bytes()));
            bytes.extend(e.event_step.iter().flat_map(|a| a.to_le_bytes()));
            bytes.extend(e.event_kind.iter());
            (name, bytes)
        })
        .collect()
}

fn kill_after_first_block(dir: &Path) {
    let mut args = vec![
        "collect".to_string(),
        "--jobs".into(),
        "2".into(),
        "--out".into(),
    ];
    args.push(dir.display().to_string());
    args.extend(COLLECT.iter().map(|s| s.to_string()));
    let mut child = Command::new(bin_dir().join("coi"))
        .args(&args)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting coi collect");
    let marker = dir.join("blocks/block-00000/done.json");
    let started = Instant::now();
    while !marker.exists() && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let _ = child.wait();
}

#[test]
fn collect_and_drift_build_a_repeatable_well_formed_dataset() {
    let _lock = pipeline_lock();
    let tmp = tempfile::tempdir().expect("tempdir");
    let a = tmp.path().join("a");
    let b = tmp.path().join("b");
    ok(&collect(&a));

    // Killed after its first block, then resumed: the same dataset as the uninterrupted run.
    kill_after_first_block(&b);
    let resumed = collect(&b);
    ok(&resumed);
    let summary: serde_json::Value =
        read_json(&b.join("collection-summary.json")).expect("collection summary");
    let (run, blocks) = (summary["blocks_run"].as_u64(), summary["blocks"].as_u64());
    assert!(run < blocks, "the resumed run redid every block: {summary}");
    let (ra, rb) = (recorded(&a), recorded(&b));
    assert_eq!(
        ra.len(),
        12,
        "1200 frames of 101-frame episodes need 12 episodes"
    );
    assert!(
        ra == rb,
        "a resumed collection must equal an uninterrupted one"
    );

    // Resuming with other settings is refused.
    let other = coi(&["collect", "--frames", "50", "--out"], &[&a]);
    assert!(!other.status.success());
    assert!(String::from_utf8_lossy(&other.stderr).contains("another configuration"));

    // Splits: by seed, disjoint, complete, outside the evaluation range.
    let splits: SplitsFile = read_json(&a.join("splits.json")).expect("splits.json");
    let mut all: Vec<u64> = splits.seeds.values().flatten().copied().collect();
    all.sort();
    let n = all.len();
    all.dedup();
    assert_eq!(all.len(), n, "a seed in two splits");
    assert_eq!(n, 12);
    assert!(all.iter().all(|s| !EVALUATION_SEEDS.contains(s)));

    // Drift twice: identical index.
    ok(&coi(&["drift", "--data"], &[&a]));
    let first = std::fs::read(a.join("index/triplets.npz")).expect("triplets");
    ok(&coi(&["drift", "--data"], &[&a]));
    assert_eq!(
        first,
        std::fs::read(a.join("index/triplets.npz")).expect("triplets")
    );

    let ds = Dataset::open(&a).expect("dataset");
    check_events(&ds);
    check_triplets(&ds);
    check_phrasings(&ds);
    check_python_reader(&ds);
    check_damaged_episode(&a);
}

/// Counter events are exactly the steps where an achievement counter rose.
fn check_events(ds: &Dataset) {
    let e = ds.load_episode(0).expect("episode 0");
    let events = episode_events(&e);
    let wood = EVENT_NAMES
        .iter()
        .position(|n| n == "collect_wood")
        .expect("kind") as u8;
    let from_counters: Vec<u32> = (1..e.len())
        .filter(|&t| e.achievements[[t, 6]] > e.achievements[[t - 1, 6]])
        .map(|t| t as u32)
        .collect();
    let from_events: Vec<u32> = events.iter().filter(|x| x.1 == wood).map(|x| x.0).collect();
    assert_eq!(from_counters, from_events);
    let explore = events
        .iter()
        .filter(|x| EVENT_NAMES[x.1 as usize] == "explore")
        .count();
    assert!(explore > 0, "no explore milestone in 100 steps of play");
}

fn check_triplets(ds: &Dataset) {
    let cfg = ds.report.config;
    assert!(!ds.triplets.is_empty());
    for t in &ds.triplets {
        let steps = ds.episodes[t.episode as usize].steps;
        assert!(
            t.obs < t.goal && t.goal < steps,
            "{t:?} outside its episode"
        );
        assert_eq!(u32::from(t.k), t.goal - t.obs);
        if t.drift != 0 {
            assert!((cfg.k_min..=cfg.k_max).contains(&u32::from(t.k)), "{t:?}");
        } else {
            assert_eq!(u32::from(t.k), cfg.fixed_k);
        }
    }
    let count = |v: Variant| ds.triplets.iter().filter(|t| t.is_in(v)).count();
    let forward: Vec<&Triplet> = ds.triplets.iter().filter(|t| t.drift == 1).collect();
    assert!(!forward.is_empty(), "forward drift present");
    assert_eq!(count(Variant::ForwardOnly), forward.len());
    assert_eq!(
        count(Variant::GoalDrift),
        count(Variant::BackwardOnly) + count(Variant::ForwardOnly)
    );
    assert!(count(Variant::BackwardOnceFixed) > 0);
    let targets: Vec<&str> = ds.report.targets.iter().map(String::as_str).collect();
    assert!(
        ds.triplets
            .iter()
            .all(|t| targets.contains(&EVENT_NAMES[t.event as usize].as_str()))
    );
}

fn check_phrasings(ds: &Dataset) {
    let phrasings = Phrasings::builtin().expect("phrasings");
    for entry in &ds.episodes {
        let e = Episode::load_without_images(&ds.dir.root.join(&entry.path)).expect("episode");
        for text in e.meta.instructions.values() {
            assert!(phrasings.event_of(text).is_some(), "{text:?}");
            assert!(
                !phrasings.is_held_out(text),
                "held-out {text:?} in collected data"
            );
        }
    }
    for t in &ds.triplets {
        let train = ds.phrasings(t.event, false);
        assert!(train.len() >= 6);
        assert!(train.iter().all(|p| !phrasings.is_held_out(p)));
    }
}

const PY_CHECK: &str = r#"
import json, sys
import numpy as np
from coi_training import PlayData, VARIANTS
d = PlayData(sys.argv[1])
out = {"triplets": {v: {s: int(len(d.triplets(v, s)["episode"])) for s in ("train", "validation", "test")} for v in VARIANTS}}
t = d.triplets("goal_drift", "train")
rows = np.arange(min(50, len(t["episode"])))
obs, goal, texts, k = d.triplet_batch("train", t, rows, np.random.default_rng(0))
out["obs_sum"] = int(obs.astype(np.uint64).sum())
out["goal_sum"] = int(goal.astype(np.uint64).sum())
p = d.hindsight("train", epoch=0)
g = p["goal"]
out["pairs"] = int(len(g))
out["hindsight_ok"] = bool(((g < 0) | ((g > p["step"]) & (g - p["step"] <= 40))).all())
rows = np.flatnonzero(g >= 0)[:50]
hobs, hgoal, _, has_goal, _ = d.hindsight_batch("train", p, rows)
out["hindsight_pairs"] = [[int(p["episode"][r]), int(p["step"][r]), int(p["goal"][r])] for r in rows]
out["hindsight_sums"] = [int(hobs.astype(np.uint64).sum()), int(hgoal.astype(np.uint64).sum()), int(has_goal.sum())]
held = {x for e in range(len(d.event_names)) for x in d.instructions(e, held_out=True)}
out["held_out_in_train"] = any(x in held for x in texts)
out["skipped"] = d.frames("train").skipped
print(json.dumps(out))
"#;

/// The sum of the pixel values of frame `t` of `e`.
fn frame_sum(e: &Episode, t: usize) -> u64 {
    e.frame
        .index_axis(ndarray::Axis(0), t)
        .iter()
        .map(|&v| u64::from(v))
        .sum()
}

fn check_python_reader(ds: &Dataset) {
    let py = python_json(PY_CHECK, &[&ds.dir.root]);
    for v in Variant::ALL {
        for s in Split::ALL {
            assert_eq!(
                py["triplets"][v.name()][s.name()],
                ds.triplets(v, s).len(),
                "{} {}",
                v.name(),
                s.name()
            );
        }
    }
    let train = ds.triplets(Variant::GoalDrift, Split::Train);
    let mut obs_sum = 0u64;
    let mut goal_sum = 0u64;
    for t in train.iter().take(50) {
        let e = ds.load_episode(t.episode).expect("episode");
        obs_sum += frame_sum(&e, t.obs as usize);
        goal_sum += frame_sum(&e, t.goal as usize);
    }
    assert_eq!(
        py["obs_sum"], obs_sum,
        "Python and Rust read different frames"
    );
    assert_eq!(py["goal_sum"], goal_sum);
    assert_eq!(py["hindsight_ok"], true);
    // The trainer's hindsight batch gathers the frames its pairs name.
    let (mut obs, mut goal, mut n) = (0u64, 0u64, 0u64);
    for pair in py["hindsight_pairs"].as_array().expect("pairs") {
        let [ep, step, g] = [0, 1, 2].map(|i| pair[i].as_u64().expect("index"));
        let e = ds.load_episode(ep as u32).expect("episode");
        obs += frame_sum(&e, step as usize);
        goal += frame_sum(&e, g as usize);
        n += 1;
    }
    assert!(n > 0, "no hindsight pair with a goal");
    assert_eq!(py["hindsight_sums"], serde_json::json!([obs, goal, n]));
    assert_eq!(py["held_out_in_train"], false);
    assert!(py["pairs"].as_u64().expect("pairs") > 0);
}

/// A truncated chunk: named and skipped by `coi drift` and by the Python reader.
fn check_damaged_episode(root: &Path) {
    let victim: PathBuf = list_episodes(&root.join("blocks"))
        .into_iter()
        .find(|d| {
            let e = Episode::load_without_images(d).expect("episode");
            let seed = e.meta.seed;
            let splits: SplitsFile = read_json(&root.join("splits.json")).expect("splits");
            splits.seeds[&Split::Train].contains(&seed)
        })
        .expect("a training episode");
    let chunk = victim.join("chunk-000000.npz");
    let bytes = std::fs::read(&chunk).expect("chunk");
    std::fs::write(&chunk, &bytes[..bytes.len() / 2]).expect("truncating");
    let name = chunk.display().to_string();

    // The index still lists the episode: the Python cache build meets the damage itself.
    let _ = std::fs::remove_dir_all(root.join("cache"));
    let py = python_json(PY_CHECK, &[root]);
    let skipped = py["skipped"].as_array().expect("skipped");
    assert_eq!(skipped.len(), 1, "{skipped:?}");
    assert!(
        skipped[0]["reason"]
            .as_str()
            .expect("reason")
            .contains(&name)
    );

    let out = coi(&["drift", "--data"], &[root]);
    ok(&out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("skipped") && stderr.contains(&name),
        "{stderr}"
    );
    let ds = Dataset::open(root).expect("dataset");
    assert_eq!(ds.episodes.len(), 11);
    assert_eq!(ds.report.skipped.len(), 1);
}
