//! DAgger through the runtime: env-bridge records at every state the scripted expert's action
//! under the instruction in force (a label the policy never sees) and the oracle goal the
//! policy acted on, and the trainer's loader pairs each state with that very goal frame.

use std::path::{Path, PathBuf};

use coi_recording::Episode;
use coi_tests::{deployment, pipeline_lock, python_json, run_task};

fn weights_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights")
}

fn task(name: &str, policy: &str, extra: &str) -> String {
    format!(
        r#"name = "{name}"
seed = 11
episodes = 1
labels = true
sync_schedule = true
weights_dir = "{}"
{extra}
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = 80

[policy]
{policy}

[[instructions]]
text = "chop a tree"
"#,
        weights_dir().display()
    )
}

#[test]
fn the_label_of_the_acting_expert_is_its_own_action() {
    // Same state, same instruction, same expert: a label taken from another step, another
    // instruction or no state at all would differ somewhere in 80 steps.
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let run = run_task(
        dir.path(),
        &task("dagger-expert", "kind = \"expert\"\nsurvival = true", ""),
        &deployment("dagger-expert"),
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let ep = Episode::load_without_images(&run.recordings()[0]).expect("episode");
    let n = ep.len();
    assert_eq!(n, 81);
    assert_eq!(ep.expert_action[n - 1], -1, "no label on the last frame");
    let moved = (0..n - 1).filter(|&t| ep.action[t] != 0).count();
    assert!(
        moved > 40,
        "the expert barely acted ({moved} non-noop steps)"
    );
    for t in 0..n - 1 {
        assert_eq!(ep.expert_action[t], ep.action[t], "step {t}");
    }
}

#[test]
fn a_policy_rollout_records_the_experts_labels_and_the_oracle_goal_it_acted_on() {
    let _lock = pipeline_lock();
    let dir = tempfile::tempdir().expect("tempdir");
    let extra = "[oracle]\nevery = 10\nhorizon = 10\n\n\
                 [imaginator]\nenabled = true\nproducer = \"oracle\"\nevery = 10\n";
    let run = run_task(
        dir.path(),
        &task("dagger-policy", "kind = \"policy-net\"", extra),
        &deployment("dagger-policy"),
    );
    assert!(run.output.status.success(), "{}", run.stderr());
    let ep = Episode::load_without_images(&run.recordings()[0]).expect("episode");
    let n = ep.len();
    assert!(
        (0..n - 1).all(|t| ep.expert_action[t] >= 0),
        "a state without label"
    );
    let disagree = (0..n - 1)
        .filter(|&t| ep.expert_action[t] != ep.action[t])
        .count();
    assert!(disagree > 0, "the labels are the policy's own actions");
    assert_eq!(
        ep.oracle_step.to_vec(),
        (0..8).map(|k| k * 10).collect::<Vec<u64>>()
    );
    let with_goal: Vec<usize> = (0..n - 1).filter(|&t| ep.goal_step[t] >= 0).collect();
    assert!(
        with_goal.len() > n / 2,
        "{} of {n} steps had a goal",
        with_goal.len()
    );
    for &t in &with_goal {
        let g = ep.goal_step[t] as u64;
        assert!(
            ep.oracle_step.iter().any(|&s| s == g),
            "step {t}: goal from step {g} has no oracle frame"
        );
        assert!(g <= t as u64, "step {t} acted on a goal made later, at {g}");
    }
    // The trainer's loader: one sample per labelled state, its goal the oracle frame of the
    // goal's source step.
    let runs = dir.path().join("runs");
    let checked = python_json(
        r#"
import sys, json, glob, numpy as np
from coi_training.dagger import DaggerData
d = DaggerData([sys.argv[1]])
z = np.load(glob.glob(sys.argv[1] + "/*/episodes/*/chunk-000000.npz")[0])
ok = 0
for i in range(len(z["goal_step"])):
    g = int(z["goal_step"][i])
    if g < 0 or z["expert_action"][i] < 0:
        continue
    want = z["oracle_frame"][list(z["oracle_step"]).index(g)]
    assert np.array_equal(d.oracle[d.goal_index[i]], want), i
    assert int(d.labels[i]) == int(z["expert_action"][i]), i
    ok += 1
# A policy with history sees each state's frame, then the frame one step earlier.
labelled = z["expert_action"] >= 0
row = np.cumsum(labelled) - 1
obs = d.batch(row[labelled], np.random.default_rng(0), 0.0, history=1)[0]
for j, t in enumerate(np.flatnonzero(labelled)):
    assert np.array_equal(obs[j, ..., :3], z["frame"][t]), t
    assert np.array_equal(obs[j, ..., 3:], z["frame"][max(t - 1, 0)]), t
print(json.dumps({"samples": len(d), "checked": ok, "no_goal": int((d.goal_index < 0).sum()),
                  "history_checked": int(labelled.sum())}))
"#,
        &[&runs],
    );
    assert_eq!(checked["samples"], (n - 1) as u64, "{checked}");
    assert!(
        checked["checked"].as_u64().expect("checked") > 20,
        "{checked}"
    );
    assert!(
        checked["history_checked"].as_u64().expect("history") > 20,
        "{checked}"
    );
}
