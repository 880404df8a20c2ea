//! The learned PolicyNet acting through the real runtime with the committed weights: with the
//! oracle's goals (env-bridge forks the world, imaginator-proc embeds the look-ahead), and a
//! bad weights file refused before acting.

use std::path::{Path, PathBuf};

use coi_tests::{deployment, pipeline_lock, run_task};

fn weights_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights")
}

fn task(name: &str, weights_dir: &Path, producer: &str, extra: &str) -> String {
    format!(
        r#"name = "{name}"
seed = 7
episodes = 1
weights_dir = "{}"
{extra}
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 150

[policy]
kind = "policy-net"

[imaginator]
enabled = true
producer = "{producer}"
every = 10

[[instructions]]
text = "chop a tree"
"#,
        weights_dir.display()
    )
}

#[test]
fn the_policy_net_acts_on_oracle_goals() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let oracle = "[oracle]\nevery = 10\nhorizon = 10\n";
    let run = run_task(
        dir.path(),
        &task("learned", &weights_dir(), "oracle", oracle),
        &deployment("learned"),
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let ep = run.episode(0);
    // Peaceful rules still keep Crafter's lava, and sampled actions follow goal arrival times,
    // so a walk into lava can end the episode early on another machine: that is the only
    // early end allowed.
    let steps = ep["steps"].as_u64().expect("steps");
    assert!(steps == 150 || ep["died"] == true, "{ep}");
    assert!(steps >= 20, "too short to test goals: {ep}");
    assert_eq!(ep["missed_actions"], 0, "{ep}");
    let goals = ep["goals"].as_u64().expect("goals");
    assert!(
        goals >= steps / 10,
        "one oracle goal every 10 frames, got {goals} in {steps} steps"
    );
    assert!(ep["goals_acted_on"].as_u64().expect("acted on") > 0);
    // Every goal is a goal map of the policy's size, and none is the zero ("no goal") map.
    let card: serde_json::Value = serde_json::from_slice(
        &std::fs::read(weights_dir().join("policy_net.json")).expect("policy card"),
    )
    .expect("card json");
    let dim = card["config"]["goal_dim"].as_u64().expect("goal_dim");
    assert_eq!(ep["goal_dims"], serde_json::json!([dim]), "{ep}");
    let norm = ep["smallest_goal_norm"].as_f64().expect("norm");
    assert!(norm > 0.1, "a goal close to the zero map: norm {norm}");
}

#[test]
fn a_bad_weights_file_is_refused_before_acting() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let bad = dir.path().join("weights");
    std::fs::create_dir_all(&bad).expect("dir");
    for name in ["policy_net.json", "text_prior.json", "memory.json"] {
        let _ = std::fs::copy(weights_dir().join(name), bad.join(name));
    }
    let good = std::fs::read(weights_dir().join("policy_net.safetensors")).expect("weights");
    std::fs::write(bad.join("policy_net.safetensors"), &good[..good.len() / 3]).expect("truncated");
    let run = run_task(
        dir.path(),
        &task("bad", &bad, "noise", ""),
        &deployment("bad"),
    );
    assert!(!run.output.status.success());
    let stderr = run.stderr();
    assert!(
        stderr.contains("not retried"),
        "a setup problem is not restarted: {stderr}"
    );
    let log = std::fs::read_to_string(run.run_dir.expect("run dir").join("logs/policy-proc.log"))
        .expect("log");
    assert!(
        log.contains("policy_net.safetensors") && log.contains("refusing to start"),
        "{log}"
    );
}
