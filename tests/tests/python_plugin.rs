//! Python joins a deployment through `python/coi_plugins`: its payload mirrors agree with the
//! Rust types, a Python goal producer takes imaginator-proc's place (the Rust PolicyNet acts on
//! its goals, the supervisor restarts it like any process), its text prior gives the goals of
//! the Rust one, and the example subscriber watches a running deployment read-only.

use std::mem::{align_of, offset_of, size_of};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use candle_core::{Device, Tensor};
use coi_protocol::Topic;
use coi_protocol::payload::{
    Action, Frame, Goal, Imagination, Instruction, OracleFrame, Status, Tick, WorldState,
};
use coi_tests::{deployment, faults, pipeline_lock, python_json, run_task};
use serde_json::{Value, json};

fn weights_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights")
}

fn field_size<T, F>(_: impl Fn(&T) -> &F) -> usize {
    size_of::<F>()
}

/// A payload's layout and service settings as the Python mirror reports them.
macro_rules! layout {
    ($ty:ident, [$($field:ident),* $(,)?]) => {
        (stringify!($ty), json!({
            // SAFETY: only reads the name the derive attached.
            "type_name": unsafe { <$ty as coi_protocol::iceoryx2::prelude::ZeroCopySend>::type_name() },
            "size": size_of::<$ty>(),
            "align": align_of::<$ty>(),
            "fields": [$([stringify!($field), offset_of!($ty, $field), field_size(|t: &$ty| &t.$field)]),*],
            "service": <$ty as Topic>::SERVICE,
            "history": <$ty as Topic>::HISTORY,
            "max_buffer": <$ty as Topic>::MAX_BUFFER,
            "max_publishers": <$ty as Topic>::MAX_PUBLISHERS,
            "max_subscribers": <$ty as Topic>::MAX_SUBSCRIBERS,
            "wakes": <$ty as Topic>::WAKES,
        }))
    };
}

#[test]
fn the_python_payload_mirrors_are_the_rust_layouts() {
    let rust: serde_json::Map<String, Value> = [
        layout!(
            Frame,
            [
                episode,
                step,
                seed,
                rendered_ns,
                sent_ns,
                flags,
                instruction_id,
                pixels
            ]
        ),
        layout!(
            WorldState,
            [
                episode,
                step,
                player_x,
                player_y,
                world_width,
                world_height,
                daylight,
                facing_x,
                facing_y,
                sleeping,
                dead,
                inventory,
                achievements,
                semantic
            ]
        ),
        layout!(
            Action,
            [
                episode, step, goal_seq, goal_step, decide_ns, action, source, flags, reserved
            ]
        ),
        layout!(Instruction, [id, len, published_ns, text]),
        layout!(
            Imagination,
            [
                seq,
                source_episode,
                source_step,
                started_ns,
                finished_ns,
                instruction_id,
                producer,
                pixels
            ]
        ),
        layout!(
            Goal,
            [
                seq,
                source_episode,
                source_step,
                published_ns,
                instruction_id,
                producer,
                dim,
                reserved,
                embedding
            ]
        ),
        layout!(
            OracleFrame,
            [
                source_episode,
                source_step,
                steps,
                instruction_id,
                reserved,
                pixels
            ]
        ),
        layout!(
            Status,
            [
                sent_ns,
                episode,
                step,
                frames,
                outputs,
                missed_deadlines,
                refused,
                process,
                state,
                pid,
                message_kind,
                message_len,
                reserved,
                message
            ]
        ),
        layout!(Tick, [episode, step]),
    ]
    .into_iter()
    .map(|(name, v)| (name.to_string(), v))
    .collect();
    let python = python_json(
        r#"
import ctypes, json
from coi_plugins import payloads as p
print(json.dumps({t.__name__: {
    "type_name": t.type_name(), "size": ctypes.sizeof(t), "align": ctypes.alignment(t),
    "fields": [[n, getattr(t, n).offset, getattr(t, n).size] for n, _ in t._fields_],
    "service": t.SERVICE, "history": t.HISTORY, "max_buffer": t.MAX_BUFFER,
    "max_publishers": t.MAX_PUBLISHERS, "max_subscribers": t.MAX_SUBSCRIBERS, "wakes": t.WAKES,
} for t in p.ALL}))
"#,
        &[],
    );
    for (name, want) in &rust {
        assert_eq!(
            &python[name], want,
            "the Python mirror of {name} differs from Rust"
        );
    }
    let mirrored: Vec<_> = python.as_object().expect("object").keys().collect();
    assert_eq!(
        mirrored.len(),
        rust.len(),
        "payloads mirrored: {mirrored:?}"
    );
}

#[test]
fn the_python_constants_are_the_rust_ones() {
    use coi_protocol::payload::{GoalProducer, MessageKind, NO_GOAL, ProcessKind, ProcessState};
    let python = python_json(
        r#"
import json
from coi_plugins import payloads as p
print(json.dumps([p.PRODUCER_PYTHON, [p.PROCESS_IMAGINATOR, p.PROCESS_LINK, p.PROCESS_REMOTE_LINK],
                  [p.STATE_STARTING, p.STATE_RUNNING, p.STATE_FINISHED, p.STATE_FAILED],
                  [p.MESSAGE_NONE, p.MESSAGE_NOTE, p.MESSAGE_REFUSAL],
                  [p.Frame.EPISODE_START, p.Frame.EPISODE_END, p.Frame.PLAYER_DIED],
                  str(p.NO_GOAL)]))
"#,
        &[],
    );
    let states = [
        ProcessState::Starting,
        ProcessState::Running,
        ProcessState::Finished,
        ProcessState::Failed,
    ];
    let messages = [MessageKind::None, MessageKind::Note, MessageKind::Refusal];
    let kinds = [
        ProcessKind::Imaginator,
        ProcessKind::Link,
        ProcessKind::RemoteLink,
    ];
    let rust = json!([
        GoalProducer::Python as u32,
        kinds.map(|k| k as u32),
        states.map(|s| s as u32),
        messages.map(|m| m as u32),
        [Frame::EPISODE_START, Frame::EPISODE_END, Frame::PLAYER_DIED],
        NO_GOAL.to_string(),
    ]);
    assert_eq!(python, rust);
}

/// The committed text prior run by candle on the cached MiniLM embedding of `text`.
fn rust_text_prior(text: &str) -> Vec<f32> {
    let w = weights_dir();
    let rows: Value = serde_json::from_slice(
        &std::fs::read(w.join("instruction_embeddings.json")).expect("embeddings card"),
    )
    .expect("json");
    let row = rows
        .as_array()
        .expect("rows")
        .iter()
        .position(|r| r["text"] == text)
        .expect("a cached phrasing");
    let cache =
        candle_core::safetensors::load(w.join("instruction_embeddings.safetensors"), &Device::Cpu)
            .expect("embeddings");
    let embedding = cache["embeddings"].get(row).expect("row");
    let prior = coi_models::TextPrior::open(&w.join("text_prior.safetensors")).expect("prior");
    prior
        .forward(&embedding.unsqueeze(0).expect("batch"))
        .and_then(|g: Tensor| g.squeeze(0))
        .and_then(|g| g.to_vec1::<f32>())
        .expect("forward")
}

#[test]
fn the_python_text_prior_gives_the_goals_of_the_rust_one() {
    let python = python_json(
        r#"
import json, sys
from coi_plugins.text_prior import TextPrior
prior = TextPrior({"weights_dir": sys.argv[1]})
print(json.dumps({"chop": prior.goal("chop a tree").tolist(),
                  "shouted": prior.goal("  Chop a tree ").tolist(),
                  "unknown": prior.goal("recite a poem")}))
"#,
        &[&weights_dir()],
    );
    let rust = rust_text_prior("chop a tree");
    let goal: Vec<f64> = serde_json::from_value(python["chop"].clone()).expect("goal");
    assert_eq!(goal.len(), rust.len());
    let worst = goal
        .iter()
        .zip(&rust)
        .map(|(p, r)| (p - f64::from(*r)).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-4, "numpy and candle differ by {worst}");
    assert!(
        rust.iter().map(|v| v.abs()).sum::<f32>() > 1.0,
        "a zero goal"
    );
    assert_eq!(python["shouted"], python["chop"], "MiniLM is uncased");
    assert_eq!(
        python["unknown"],
        Value::Null,
        "a goal for a phrasing it has no embedding of"
    );
}

fn python_task(name: &str, steps: u32, extra: &str) -> String {
    format!(
        r#"name = "{name}"
seed = 7
episodes = 1
weights_dir = "{}"

[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = {steps}

[policy]
kind = "policy-net"

[imaginator]
enabled = true
producer = "python"
plugin = "coi_plugins.text_prior:TextPrior"
every = 10

[restart]
backoff_ms = 20
backoff_max_ms = 100

[[instructions]]
text = "chop a tree"
{extra}"#,
        weights_dir().display()
    )
}

#[test]
fn the_policy_acts_on_the_goals_of_a_python_producer_that_is_restarted_when_killed() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("python-producer");
    let run = run_task(
        dir.path(),
        &python_task("python-producer", 800, &faults(&[("imaginator-proc", 150)])),
        &name,
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let ep = run.episode(0);
    let steps = ep["steps"].as_u64().expect("steps");
    // Sampled actions follow goal arrival times: a walk into lava may end it early.
    assert!(steps == 800 || ep["died"] == true, "{ep}");
    assert!(steps >= 400, "too short to see the restart: {ep}");
    assert_eq!(ep["missed_actions"], 0, "{ep}");
    assert_eq!(ep["goal_producers"], json!(["python"]), "{ep}");
    let card: Value = serde_json::from_slice(
        &std::fs::read(weights_dir().join("policy_net.json")).expect("policy card"),
    )
    .expect("card json");
    assert_eq!(ep["goal_dims"], json!([card["config"]["goal_dim"]]), "{ep}");
    let goals = ep["goals"].as_u64().expect("goals");
    // Before the kill at step 150 at most 16 goals (steps 0, 10, …, 150); the rest came from
    // the restarted producer, whose interpreter takes a few hundred frames to start.
    assert!(goals > 16, "{goals} goals in {steps} steps: {ep}");
    assert!(ep["goals_acted_on"].as_u64().expect("acted on") > 0, "{ep}");
    let restarts = ep["restarts"].as_array().expect("restarts");
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0]["process"], "imaginator-proc");
    assert!(
        restarts[0]["first_output_ms"].as_f64().is_some(),
        "the restarted Python producer published no goal: {restarts:?}"
    );
    run.assert_nothing_left(&name);
}

#[test]
fn the_python_subscriber_watches_a_running_deployment() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("python-watch");
    let venv = coi_protocol::PythonEnv::locate().expect("the project venv (./setup.sh)");
    let watcher = Command::new(venv.root.join("bin/python"))
        .args([
            "-m",
            "coi_plugins.watch",
            "--deployment",
            &name,
            "--frames",
            "100",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting the watcher");
    let run = run_task(dir.path(), &python_task("python-watch", 600, ""), &name);
    // The watcher ends on its 100th frame, or 2 s after the deployment's frames lost their
    // publisher; a watcher still there well after that is a failure, not a hang.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let mut watcher = watcher;
    while watcher.try_wait().expect("the watcher").is_none() {
        if std::time::Instant::now() >= deadline {
            let _ = watcher.kill();
            panic!("the Python watcher outlived the deployment");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let out = watcher.wait_with_output().expect("the watcher");
    assert!(run.output.status.success(), "{}", run.stderr());
    assert!(
        out.status.success(),
        "watcher: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let summary: Value =
        serde_json::from_str(stdout.lines().last().expect("a summary")).expect("json");
    assert_eq!(summary["frames"], 100, "{summary}");
    assert!(summary["goals"].as_u64().expect("goals") >= 5, "{summary}");
    assert_eq!(summary["producers"], json!([8]), "{summary}");
    assert_eq!(run.episode(0)["missed_actions"], 0);
}
