//! Failure behaviour with the real processes: SIGKILL each of them mid-episode.

use coi_recording::Episode;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use coi_tests::{
    bin_dir, deployment, expert_task, faults, faults_after_recovery, pipeline_lock, run_folder,
    run_task,
};

#[test]
fn killing_the_imaginator_five_times_loses_no_frame_and_no_action() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("kill-imaginator");
    // A short, flat backoff: the kills come a fraction of a second apart at lockstep speed.
    // Each kill waits for the restarted imaginator's first goal; the episode leaves the last
    // one 2000 steps to publish it.
    let extra = format!(
        "[imaginator]\ndelay_ms = 100\nevery = 25\n\n[restart]\nbackoff_ms = 20\nbackoff_max_ms = 100\n\n{}",
        faults_after_recovery(&[300, 700, 1100, 1500, 1900].map(|s| ("imaginator-proc", s)))
    );
    let run = run_task(
        dir.path(),
        &expert_task("kill-imaginator", 1000, 4000, &extra),
        &name,
    );
    assert!(run.output.status.success(), "coi failed:\n{}", run.stderr());
    let ep = run.episode(0);

    let restarts = ep["restarts"].as_array().expect("restarts");
    let imaginator: Vec<_> = restarts
        .iter()
        .filter(|r| r["process"] == "imaginator-proc")
        .collect();
    assert_eq!(imaginator.len(), 5, "restarts: {restarts:?}");
    let latencies: Vec<_> = imaginator
        .iter()
        .map(|r| r["first_output_ms"].clone())
        .collect();
    eprintln!("restarted imaginator, ms to first goal: {latencies:?}");
    for r in &imaginator {
        let ms = r["first_output_ms"].as_f64().unwrap_or(f64::INFINITY);
        assert!(
            ms <= 2000.0,
            "a restarted imaginator took {ms} ms to publish a goal: {r}"
        );
    }
    assert!(
        restarts.iter().all(|r| r["process"] == "imaginator-proc"),
        "{restarts:?}"
    );

    // The env loop lost no frame and the policy answered every one of them.
    assert_eq!(ep["missed_actions"], 0, "{ep}");
    let episodes = run.recordings();
    assert_eq!(episodes.len(), 1);
    let rec = Episode::load(&episodes[0]).expect("recording");
    assert!(rec.meta.complete);
    assert_eq!(rec.len(), 4001);
    assert!(rec.step.iter().enumerate().all(|(i, s)| *s == i as u64));
    assert_eq!(rec.action_missed.sum(), 0);

    // The policy kept acting on its last goal while the imaginator was down.
    assert_eq!(ep["actions_that_lost_their_goal"], 0, "{ep}");
    assert!(ep["goals_acted_on"].as_u64().expect("count") >= 6, "{ep}");

    run.assert_nothing_left(&name);
}

#[test]
fn killing_the_policy_applies_noop_on_the_deadline_and_the_restarted_policy_resumes() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("kill-policy");
    let extra = format!(
        "[pacing]\nmode = \"lockstep\"\ndeadline_ms = 100\n\n{}",
        faults(&[("policy-proc", 200)])
    );
    let run = run_task(
        dir.path(),
        &expert_task("kill-policy", 1001, 600, &extra),
        &name,
    );
    assert!(run.output.status.success(), "coi failed:\n{}", run.stderr());
    let ep = run.episode(0);
    let missed = ep["missed_actions"].as_u64().expect("missed");
    assert!(missed >= 1, "no missed deadline was counted: {ep}");
    let restarts = ep["restarts"].as_array().expect("restarts");
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0]["process"], "policy-proc");
    assert!(
        restarts[0]["first_output_ms"].as_f64().is_some(),
        "{restarts:?}"
    );

    let rec = Episode::load(&run.recordings()[0]).expect("recording");
    assert_eq!(rec.len(), 601);
    let missed_steps: Vec<usize> = (0..rec.len())
        .filter(|&i| rec.action_missed[i] == 1)
        .collect();
    assert_eq!(missed_steps.len() as u64, missed);
    assert!(missed_steps.iter().all(|&s| s >= 200), "{missed_steps:?}");
    // Missed frames got noop; after the restart the policy answers again.
    assert!(missed_steps.iter().all(|&s| rec.action[s] == 0));
    let last_missed = *missed_steps.last().expect("one");
    assert!(
        last_missed < 500,
        "the policy did not resume: last miss at {last_missed}"
    );
    assert!((last_missed + 1..600).all(|s| rec.action_missed[s] == 0));
}

#[test]
fn killing_the_env_bridge_leaves_a_readable_recording() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("kill-env");
    let extra = faults(&[("env-bridge", 300)]);
    let run = run_task(
        dir.path(),
        &expert_task("kill-env", 1002, 400, &extra),
        &name,
    );
    assert!(run.output.status.success(), "coi failed:\n{}", run.stderr());
    let episodes = run.recordings();
    assert_eq!(
        episodes.len(),
        2,
        "the killed attempt and the rerun: {episodes:?}"
    );
    let killed = Episode::load(&episodes[0]).expect("the killed episode is readable");
    assert!(!killed.meta.complete);
    // Whole chunks only, and at most the writer's chunks in flight lost: killed at step 300
    // with 64-step chunks, 4 whole chunks were due; a busy disk may hold back 3 of them.
    let chunk = killed.meta.chunk_steps;
    let due = 301 / chunk;
    assert!(
        killed.len().is_multiple_of(chunk)
            && killed.len() >= (due - coi_recording::CHUNKS_IN_FLIGHT) * chunk
            && killed.len() <= due * chunk,
        "{} steps",
        killed.len()
    );
    assert!(killed.step.iter().enumerate().all(|(i, s)| *s == i as u64));
    let rerun = Episode::load(&episodes[1]).expect("rerun");
    assert!(rerun.meta.complete);
    assert_eq!(rerun.len(), 401);
    // The rerun starts from the same world.
    assert_eq!(
        killed.frame.index_axis(ndarray::Axis(0), 0),
        rerun.frame.index_axis(ndarray::Axis(0), 0)
    );
    // The killed bridge's files went with the run.
    run.assert_nothing_left(&name);
}

#[test]
fn killing_the_env_bridge_after_an_episode_ended_goes_on_with_the_next() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("kill-env-between");
    let length = 100;
    // Episode 0's last step: the kill comes once the session has seen its end frame.
    let extra = faults(&[("env-bridge", length)]);
    let task = expert_task("kill-env-between", 1004, length as u32, &extra)
        .replace("episodes = 1", "episodes = 2");
    let run = run_task(dir.path(), &task, &name);
    assert!(
        run.output.status.success(),
        "coi failed:
{}",
        run.stderr()
    );
    assert!(
        run.stderr().contains("env-bridge killed by signal 9"),
        "the fault did not fire:\n{}",
        run.stderr()
    );
    let recordings = run.recordings();
    let names: Vec<String> = recordings
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let first: Vec<&String> = names
        .iter()
        .filter(|n| n.starts_with("ep-00000-"))
        .collect();
    assert_eq!(
        first.len(),
        1,
        "episode 0 ran again after its end: {names:?}"
    );
    for episode in 0..2u64 {
        let complete = recordings
            .iter()
            .any(|p| Episode::load(p).is_ok_and(|e| e.meta.episode == episode && e.meta.complete));
        assert!(
            complete,
            "episode {episode} has no complete recording: {names:?}"
        );
    }
    let rec = Episode::load(&recordings[0]).expect("episode 0");
    assert_eq!(rec.len(), length as usize + 1);
    run.assert_nothing_left(&name);
}

/// The first recorded chunk under a `coi run --out` folder, once there is one.
fn first_chunk(out: &Path) -> Option<PathBuf> {
    let run = std::fs::read_dir(out).ok()?.next()?.ok()?.path();
    let episode = std::fs::read_dir(run.join("episodes"))
        .ok()?
        .next()?
        .ok()?
        .path();
    Some(episode.join("chunk-000000.npz")).filter(|c| c.exists())
}

#[test]
fn ctrl_c_ends_a_run_as_interrupted_with_exit_status_130_and_its_partial_results() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let task = dir.path().join("task.toml");
    std::fs::write(&task, expert_task("interrupt", 11, 1_000_000, "")).expect("task file");
    let out = dir.path().join("runs");
    let coi = Command::new(bin_dir().join("coi"))
        .args([
            "run",
            "--quiet",
            "--deployment",
            &deployment("interrupt"),
            "--out",
        ])
        .arg(&out)
        .arg(&task)
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting coi");
    // Interrupt only once the episode is truly under way: its first chunk is on disk.
    let started = Instant::now();
    while first_chunk(&out).is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(180),
            "no chunk recorded"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // SAFETY: kill(2) on the child we started and have not yet waited for.
    assert_eq!(unsafe { libc::kill(coi.id() as i32, libc::SIGINT) }, 0);
    let output = coi.wait_with_output().expect("waiting for coi");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted"), "{stderr}");
    let summary = run_folder(&out).1.expect("summary.json");
    let steps = summary["episodes"][0]["steps"].as_u64().expect("steps");
    assert!(steps > 0 && steps < 1_000_000, "{summary}");
}
