//! Nothing left behind, nothing lost: a SIGKILL storm, a SIGKILLed supervisor, and a restarted
//! policy that takes the goal in force at once.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use coi_protocol::Deployment;
use coi_recording::Episode;
use coi_tests::{bin_dir, deployment, expert_task, faults, pipeline_lock, run_task};

/// Restart fast and often: the kills come a fraction of a second apart at lockstep speed.
const RESTART: &str = "[restart]\nmax_restarts = 100\nbackoff_ms = 20\nbackoff_max_ms = 100\n";

#[test]
fn a_restarted_policy_takes_the_goal_in_force_at_once() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("goal-in-force");
    // Goals every 200 frames: after each kill the policy comes back long before the next one,
    // so only the goal service's history can give it a goal.
    let kills: Vec<_> = [300, 700, 1100, 1500, 1900]
        .map(|s| ("policy-proc", s))
        .to_vec();
    let extra = format!(
        "[imaginator]\ndelay_ms = 20\nevery = 200\n\n[pacing]\nmode = \"lockstep\"\ndeadline_ms = 100\n\n{RESTART}\n{}",
        faults(&kills)
    );
    let run = run_task(
        dir.path(),
        &expert_task("goal-in-force", 1000, 2100, &extra),
        &name,
    );
    assert!(run.output.status.success(), "coi failed:\n{}", run.stderr());
    let ep = run.episode(0);
    let restarts = ep["restarts"].as_array().expect("restarts");
    assert_eq!(restarts.len(), 5, "{restarts:?}");
    assert!(ep["actions"].as_u64().expect("actions") > 1500, "{ep}");
    assert_eq!(ep["actions_that_lost_their_goal"], 0, "{ep}");
    run.assert_nothing_left(&name);
}

#[test]
fn a_sigkill_storm_of_the_imaginator_and_the_policy_loses_no_frame_and_leaves_no_file() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("storm");
    // 60 kills at random steps (a fixed seed), alternating at random between the two.
    let mut rng = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        rng
    };
    let steps = 3000;
    let mut kills: Vec<(&str, u64)> = (0..60)
        .map(|_| {
            let process = if next() % 2 == 0 {
                "policy-proc"
            } else {
                "imaginator-proc"
            };
            (process, 50 + next() % (steps - 100))
        })
        .collect();
    kills.sort_by_key(|k| k.1);
    let extra = format!(
        "[imaginator]\ndelay_ms = 20\nevery = 25\n\n[pacing]\nmode = \"lockstep\"\ndeadline_ms = 100\n\n{RESTART}\n{}",
        faults(&kills)
    );
    let started = Instant::now();
    let run = run_task(
        dir.path(),
        &expert_task("storm", 1000, steps as u32, &extra),
        &name,
    );
    let wall = started.elapsed();
    assert!(run.output.status.success(), "coi failed:\n{}", run.stderr());
    let ep = run.episode(0);
    let restarts = ep["restarts"].as_array().expect("restarts");
    // A kill that lands while its process is still restarting finds nothing to kill.
    assert!(restarts.len() >= 50, "only {} kills landed", restarts.len());
    // A restart with no output yet is one the storm struck again (or the episode ended) first:
    // allowed only when that came within the 2 s a restart may take to publish (below), in
    // steps at the episode's own rate (a faster pipeline fits more steps into 2 s).
    let fps = ep["env_fps"].as_f64().expect("env_fps");
    let within = (2.0 * fps) as u64;
    let step_of = |r: &serde_json::Value| r["at_step"].as_u64().expect("step");
    for (i, r) in restarts.iter().enumerate() {
        if r["first_output_ms"].is_null() {
            let next = restarts[i + 1..]
                .iter()
                .find(|n| n["process"] == r["process"])
                .map_or(steps, step_of);
            assert!(
                next - step_of(r) <= within,
                "a restart never published: {r} (next kill or end at step {next}, {fps:.0} steps/s)"
            );
        }
    }
    let mut latencies: Vec<f64> = restarts
        .iter()
        .filter_map(|r| r["first_output_ms"].as_f64())
        .collect();
    latencies.sort_by(f64::total_cmp);
    let p50 = latencies[latencies.len() / 2];
    let unpublished = restarts.len() - latencies.len();
    let max = latencies[latencies.len() - 1];
    let rec = Episode::load(&run.recordings()[0]).expect("recording");
    eprintln!(
        "storm: {} kills, {} frames recorded for {steps} steps, restart to first output p50 {p50:.0} ms, max {max:.0} ms ({unpublished} struck again first), {} missed actions, {} actions without a goal after holding one, {:.1} s",
        restarts.len(),
        rec.len(),
        ep["missed_actions"],
        ep["actions_that_lost_their_goal"],
        wall.as_secs_f64()
    );
    assert!(
        max <= 2000.0,
        "a restart took {max} ms to publish: {restarts:?}"
    );
    assert!(rec.meta.complete);
    assert_eq!(rec.len() as u64, steps + 1, "frames lost");
    assert!(rec.step.iter().enumerate().all(|(i, s)| *s == i as u64));
    assert!(wall < Duration::from_secs(600), "the storm took {wall:?}");
    run.assert_nothing_left(&name);
}

/// Nodes of `deployment` alive now (counted without cleaning anything up).
fn alive_nodes(deployment: &Deployment) -> usize {
    use coi_protocol::iceoryx2::prelude::*;
    let mut alive = 0;
    Node::<ipc::Service>::list(deployment.config(), |state| {
        if let NodeState::Alive(_) = state {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .expect("listing nodes");
    alive
}

fn first_chunk(out: &Path) -> bool {
    walk(out).iter().any(|p| {
        p.file_name()
            .is_some_and(|f| f.to_string_lossy().starts_with("chunk-"))
    })
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let path = entry.path();
        if path.is_dir() {
            found.extend(walk(&path));
        } else {
            found.push(path);
        }
    }
    found
}

#[test]
fn a_sigkilled_supervisor_takes_its_processes_along_and_the_next_command_removes_its_files() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let task = dir.path().join("task.toml");
    std::fs::write(&task, expert_task("orphan", 12, 1_000_000, "")).expect("task file");
    let out = dir.path().join("runs");
    let name = deployment("orphan");
    let mut coi = Command::new(bin_dir().join("coi"))
        .args(["run", "--quiet", "--deployment", &name, "--out"])
        .arg(&out)
        .arg(&task)
        .stderr(Stdio::null())
        .spawn()
        .expect("starting coi");
    let started = Instant::now();
    while !first_chunk(&out) {
        assert!(
            started.elapsed() < Duration::from_secs(180),
            "no chunk recorded"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    coi.kill().expect("SIGKILL coi");
    coi.wait().expect("reaping coi");

    // Its children die with it (PR_SET_PDEATHSIG) and leave their files behind.
    let deployment = Deployment::new(&name).expect("name");
    let killed = Instant::now();
    while alive_nodes(&deployment) > 0 {
        assert!(
            killed.elapsed() < Duration::from_secs(10),
            "a process outlived its supervisor"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        !deployment.leftover_files().is_empty(),
        "the killed run left nothing to clean"
    );

    // Any later command cleans up first and says what it removed.
    let next = Command::new(bin_dir().join("coi"))
        .args(["data", "stats", "--json", "--data"])
        .arg(dir.path().join("no-dataset"))
        .output()
        .expect("starting coi");
    let stderr = String::from_utf8_lossy(&next.stderr);
    assert!(
        stderr.contains(&format!("coi: removed stale deployment {name} (")),
        "{stderr}"
    );
    let files = deployment.leftover_files();
    assert!(files.is_empty(), "files left behind: {files:?}");
}
