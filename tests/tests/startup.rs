//! The startup contract: a process says "starting" at once and "running" when it is; the
//! supervisor gives a start its own, longer timeout and applies the heartbeat timeout after.

use coi_tests::{Run, deployment, expert_task, pipeline_lock, run_task};

/// A duration env-bridge logged: the number of milliseconds after `prefix` on a line.
fn logged_ms(log: &str, prefix: &str) -> Option<u64> {
    log.lines()
        .find_map(|l| l.strip_prefix(prefix))
        .and_then(|rest| rest.strip_suffix(" ms"))
        .and_then(|ms| ms.parse().ok())
}

/// env-bridge's own account of how long its start took.
fn start_ms(log: &str) -> Option<u64> {
    logged_ms(log, "env-bridge: Crafter started in ")
}

/// env-bridge's own account of how long episode `episode`'s world took.
fn world_ms(log: &str, episode: u64) -> Option<u64> {
    logged_ms(
        log,
        &format!("env-bridge: episode {episode} world generated in "),
    )
}

/// The heartbeat timeout of the slow-world runs: shorter than a 2048² world takes to generate.
const SLOW_HEARTBEAT_MS: u64 = 600;

/// The expert in a 2048² world (seconds to generate) under a [`SLOW_HEARTBEAT_MS`] heartbeat
/// timeout, `episodes` episodes; the successful run and env-bridge's log.
fn run_in_a_slow_world(
    dir: &std::path::Path,
    name: &str,
    seed: u64,
    steps: u32,
    episodes: u32,
) -> (Run, String) {
    let extra = format!("[restart]\nheartbeat_timeout_ms = {SLOW_HEARTBEAT_MS}\n");
    let task = expert_task(name, seed, steps, &extra)
        .replace("episodes = 1", &format!("episodes = {episodes}"))
        .replace("[rules]\n", "[rules]\nworld_size = [2048, 2048]\n");
    let run = run_task(dir, &task, &deployment(name));
    assert!(run.output.status.success(), "coi failed:\n{}", run.stderr());
    let run_dir = run.run_dir.as_ref().expect("run dir");
    let log = std::fs::read_to_string(run_dir.join("logs/env-bridge.log")).expect("env-bridge log");
    (run, log)
}

#[test]
fn a_start_slower_than_the_heartbeat_timeout_is_not_mistaken_for_a_hang() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let heartbeat_ms = SLOW_HEARTBEAT_MS;
    // The first world's generation is part of the start; at this size it takes a second or
    // more, so the start outlasts the timeout however warm the interpreter's caches are.
    let (run, log) = run_in_a_slow_world(dir.path(), "slow-start", 1001, 60, 1);
    let import = start_ms(&log).unwrap_or_else(|| panic!("no start time in the log:\n{log}"));
    let world = world_ms(&log, 0).unwrap_or_else(|| panic!("no world time in the log:\n{log}"));
    let took = import + world;
    // The case under test: a start that outlasts the heartbeat timeout.
    assert!(
        took > heartbeat_ms,
        "the start took {took} ms (Crafter {import}, the first world {world}), within the \
         {heartbeat_ms} ms heartbeat timeout"
    );
    let ep = run.episode(0);
    assert_eq!(ep["restarts"].as_array().map(Vec::len), Some(0), "{ep}");
    assert!(!run.stderr().contains("killed"), "{}", run.stderr());
}

#[test]
fn a_process_that_never_finishes_starting_is_killed_on_the_startup_timeout() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let extra = "[restart]\nstartup_timeout_ms = 300\nmax_restarts = 1\n";
    let run = run_task(
        dir.path(),
        &expert_task("stuck-start", 1001, 60, extra),
        &deployment("stuck-start"),
    );
    assert!(!run.output.status.success(), "a stuck start went unnoticed");
    let stderr = run.stderr();
    assert!(
        stderr.contains("env-bridge did not finish starting within 300ms: killed"),
        "{stderr}"
    );
    assert!(stderr.contains("env-bridge failed"), "{stderr}");
}

#[test]
fn a_world_generated_slower_than_the_heartbeat_timeout_is_not_mistaken_for_a_hang() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let heartbeat_ms = SLOW_HEARTBEAT_MS;
    // The first world counts as the start; the second is generated while running.
    let (run, log) = run_in_a_slow_world(dir.path(), "slow-world", 1003, 20, 2);
    let took = world_ms(&log, 1).unwrap_or_else(|| panic!("no world time in the log:\n{log}"));
    // The case under test: a world that outlasts the heartbeat timeout.
    assert!(
        took > heartbeat_ms,
        "the second world took {took} ms, within the {heartbeat_ms} ms heartbeat timeout"
    );
    assert!(!run.stderr().contains("killed"), "{}", run.stderr());
    for episode in 0..2 {
        let ep = run.episode(episode);
        assert_eq!(ep["restarts"].as_array().map(Vec::len), Some(0), "{ep}");
    }
}
