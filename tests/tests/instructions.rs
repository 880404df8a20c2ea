//! Invalid instructions are refused with a clear message, and nothing crashes.

use std::os::unix::ffi::OsStrExt;
use std::process::Command;
use std::time::{Duration, Instant};

use coi_protocol::payload::{INSTRUCTION_MAX_BYTES, Instruction};
use coi_protocol::{Deployment, Role};
use coi_tests::{bin_dir, deployment, expert_task, pipeline_lock, run_folder, run_task};

fn task_with_instruction(text: &str) -> String {
    format!(
        "name = \"bad\"\n[[instructions]]\ntext = {}\n",
        serde_json::to_string(text).expect("json string")
    )
}

#[test]
fn a_task_file_with_an_empty_or_long_instruction_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (text, expect) in [
        ("", "instruction is empty"),
        ("   ", "instruction is empty"),
        (
            &"a".repeat(INSTRUCTION_MAX_BYTES + 1)[..],
            "the limit is 256 bytes",
        ),
    ] {
        let run = run_task(
            dir.path(),
            &task_with_instruction(text),
            &deployment("bad-task"),
        );
        assert!(!run.output.status.success());
        let stderr = run.stderr();
        assert!(stderr.contains(expect), "expected {expect:?} in:\n{stderr}");
        assert!(
            run.run_dir.is_none(),
            "nothing may start for an invalid task"
        );
    }
}

#[test]
fn coi_instruct_refuses_invalid_utf8_with_a_clear_message() {
    let out = Command::new(bin_dir().join("coi"))
        .args(["instruct", "--deployment", "nobody"])
        .arg(std::ffi::OsStr::from_bytes(b"chop \xff tree"))
        .output()
        .expect("coi instruct");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("not valid UTF-8"), "{stderr}");
}

/// Writes raw bytes into a running deployment's instruction service, bypassing the sender's
/// checks, as a buggy peer in another language could.
fn send_raw(sender: &coi_protocol::Sender<Instruction>, id: u32, len: u32, bytes: &[u8]) {
    let mut sample = sender.loan().expect("loan");
    let ins = sample.payload_mut();
    ins.id = id;
    ins.len = len;
    ins.text[..bytes.len()].copy_from_slice(bytes);
    sender.send(sample).expect("send");
}

#[test]
fn invalid_instructions_from_a_peer_are_refused_and_the_run_goes_on() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("raw-instructions");
    let task = expert_task(
        "raw",
        1003,
        400,
        "[pacing]\nmode = \"real-time\"\nfps = 100\n",
    );
    let task_path = dir.path().join("task.toml");
    std::fs::write(&task_path, task).expect("write");
    let mut coi = Command::new(bin_dir().join("coi"))
        .args(["run", "--quiet", "--deployment", &name, "--out"])
        .arg(dir.path().join("runs"))
        .arg(&task_path)
        .spawn()
        .expect("coi run");
    // Wait until the env records its episode (frames flow), then inject.
    let runs = dir.path().join("runs");
    let recording_started = || {
        std::fs::read_dir(&runs)
            .into_iter()
            .flatten()
            .flatten()
            .any(|run| !coi_recording::list_episodes(&run.path().join("episodes")).is_empty())
    };
    let wait_until = Instant::now() + Duration::from_secs(20);
    while !recording_started() && Instant::now() < wait_until {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(recording_started(), "the pipeline did not start");
    // The probe stays connected until the run ends: receivers map a publisher's memory when
    // they next receive, so a publisher that vanished at once could take its samples along.
    let probe = Deployment::new(&name).expect("deployment");
    let node = probe.node(Role::Probe).expect("node");
    let sender = probe.sender::<Instruction>(&node).expect("sender");
    for (id, len, bytes) in [
        (900, 3, &b"ok\xff"[..]),
        (901, 300, b"too long"),
        (902, 1, b" "),
    ] {
        send_raw(&sender, id, len, bytes);
        std::thread::sleep(Duration::from_millis(100));
    }
    let started = Instant::now();
    let status = coi.wait().expect("coi exit");
    assert!(
        status.success(),
        "the run failed after invalid instructions"
    );
    assert!(started.elapsed() < Duration::from_secs(30));
    let summary = run_folder(&dir.path().join("runs"))
        .1
        .expect("summary.json");
    let ep = &summary["episodes"][0];
    assert_eq!(
        ep["restarts"],
        serde_json::json!([]),
        "something crashed: {ep}"
    );
    let refusals: Vec<String> = summary["refusals"]
        .as_array()
        .expect("refusals")
        .iter()
        .map(|r| r.as_str().unwrap_or_default().to_string())
        .collect();
    for expect in ["not valid UTF-8", "300 bytes", "instruction is empty"] {
        assert!(
            refusals.iter().any(|r| r.contains(expect)),
            "no refusal mentioning {expect:?}: {refusals:?}"
        );
    }
    // All three receivers check: env-bridge, policy-proc and imaginator-proc each refused.
    for who in ["env-bridge", "policy-proc", "imaginator-proc"] {
        assert!(
            refusals.iter().any(|r| r.starts_with(who)),
            "{who} did not refuse: {refusals:?}"
        );
    }
    assert_eq!(ep["steps"], 400);
}

#[test]
fn an_instruction_from_coi_instruct_gets_a_segment_of_its_own_in_the_results() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("instruct-segment");
    let task = dir.path().join("task.toml");
    let extra = "[pacing]\nmode = \"real-time\"\nfps = 50\n";
    std::fs::write(&task, expert_task("instruct-segment", 3, 600, extra)).expect("task file");
    let runs = dir.path().join("runs");
    let coi = Command::new(bin_dir().join("coi"))
        .args(["run", "--quiet", "--deployment", &name, "--out"])
        .arg(&runs)
        .arg(&task)
        .spawn()
        .expect("coi run");
    // Instruct once the episode is truly under way: its first chunk (64 steps) is on disk.
    let under_way = || {
        std::fs::read_dir(&runs)
            .into_iter()
            .flatten()
            .flatten()
            .flat_map(|run| coi_recording::list_episodes(&run.path().join("episodes")))
            .any(|ep| ep.join("chunk-000000.npz").exists())
    };
    let wait_until = Instant::now() + Duration::from_secs(60);
    while !under_way() && Instant::now() < wait_until {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(under_way(), "the episode did not get under way");
    let instruct = Command::new(bin_dir().join("coi"))
        .args([
            "instruct",
            "--deployment",
            &name,
            "--id",
            "1000000",
            "drink water",
        ])
        .output()
        .expect("coi instruct");
    assert!(instruct.status.success(), "{instruct:?}");
    let mut coi = coi;
    assert!(coi.wait().expect("coi exit").success());
    let (run_dir, summary) = run_folder(&runs);
    let summary = summary.expect("summary.json");
    let segments = summary["episodes"][0]["segments"]
        .as_array()
        .expect("segments")
        .clone();
    let outside: Vec<_> = segments
        .iter()
        .filter(|s| s["instruction"] == "drink water")
        .collect();
    assert_eq!(outside.len(), 1, "{segments:?}");
    let start = outside[0]["start_step"].as_u64().expect("start");
    assert!(
        start > 0 && outside[0]["task"] == "collect_drink",
        "{segments:?}"
    );
    // The recording agrees: the frames from that step on were rendered under its id.
    let episodes = coi_recording::list_episodes(&run_dir.expect("run dir").join("episodes"));
    let rec = coi_recording::Episode::load(&episodes[0]).expect("recording");
    let first = rec
        .instruction_id
        .iter()
        .position(|&id| id == 1_000_000)
        .expect("frames under the outside instruction");
    assert!(
        (first as u64).abs_diff(start) <= 1,
        "segment starts at {start}, recording at {first}"
    );
}
