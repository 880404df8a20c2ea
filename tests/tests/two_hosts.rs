//! A deployment split over two hosts: the policy acts here, imaginator-proc runs on a remote
//! host, and a link process on each side carries frames, instructions, goals, imaginations and
//! statuses over zenoh. The hosts are two network namespaces joined by a veth pair that each
//! test makes and removes itself (`coi_runtime::two_hosts`, root as in CI); each host has its
//! own deployment, so nothing crosses but through the veth.

use std::path::Path;
use std::time::{Duration, Instant};

use coi_protocol::payload::{Action, Goal, NO_GOAL};
use coi_protocol::{Deployment, Receiver, Role};
use coi_runtime::session::remote_deployment;
use coi_runtime::two_hosts::{REMOTE_ADDR, TwoHosts};
use coi_tests::{Run, deployment, pipeline_lock, start_task};

/// Frames per second of the real-time run: the link's outage is measured in frames.
const FPS: f64 = 50.0;

/// Missed deadlines the real-time run may have: 2% of its 900 frames, a tenth of the outage.
const MISSED_IN_REAL_TIME: u64 = 18;

/// Each frame waits for its action (up to 250 ms): a process restarting beside the policy on
/// 2 cores cannot make it miss one by stealing a few milliseconds.
const LOCKSTEP: &str = "mode = \"lockstep\"\ndeadline_ms = 250";

/// A run of the PolicyNet with the text prior, imagined every 10 frames on `gpu`, whose link
/// gives a silent session up after `lease_ms`.
fn task(hosts: &TwoHosts, steps: u32, pacing: &str, lease_ms: u64, extra: &str) -> String {
    let launch: Vec<String> = hosts
        .launch_remote()
        .iter()
        .map(|a| format!("{a:?}"))
        .collect();
    let weights = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/weights");
    format!(
        r#"name = "two-hosts"
seed = 11
weights_dir = {weights:?}
[rules]
peaceful = true
survival_loss = false
constant_daylight = true
episode_length = {steps}
[pacing]
{pacing}
[policy]
kind = "policy-net"
[imaginator]
producer = "text-prior"
every = 10
host = "gpu"
[hosts.gpu]
launch = [{}]
endpoint = "tcp/{REMOTE_ADDR}:7447"
lease_ms = {lease_ms}
[restart]
# The remote heartbeats are silent while the link is down (3.3 s) and until it has reconnected
# (about a second): the default 5 s (plus the lease) would leave a loaded machine little margin.
heartbeat_timeout_ms = 8000
[[instructions]]
text = "chop a tree"
{extra}"#,
        launch.join(", ")
    )
}

/// A goal that arrived on the acting host.
struct Seen {
    seq: u64,
    source_step: u64,
    instruction_id: u32,
}

/// An action the policy sent.
struct Acted {
    step: u64,
    goal_seq: u64,
}

/// The acting host's goals and actions, watched from outside (shared memory is one machine's,
/// whatever the network namespace).
struct Watch {
    _node: coi_protocol::iceoryx2::prelude::Node<coi_protocol::iceoryx2::prelude::ipc::Service>,
    goals: Receiver<Goal>,
    actions: Receiver<Action>,
}

impl Watch {
    /// Waits until the run has opened its services, then watches them.
    fn open(name: &str) -> Self {
        let deployment = Deployment::new(name).expect("deployment");
        let node = deployment.node(Role::Probe).expect("node");
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let goals = deployment.observer::<Goal>(&node, 2);
            let actions = deployment.observer::<Action>(&node, 8);
            if let (Ok(goals), Ok(actions)) = (goals, actions) {
                return Self {
                    _node: node,
                    goals,
                    actions,
                };
            }
            assert!(
                Instant::now() < deadline,
                "the run never opened its services"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Goals and actions that arrived during `span` (copied out: a held sample would keep
    /// the publisher's memory).
    fn collect(&self, span: Duration) -> (Vec<Seen>, Vec<Acted>) {
        let (mut goals, mut actions) = (Vec::new(), Vec::new());
        let until = Instant::now() + span;
        while Instant::now() < until {
            while let Some(g) = self.goals.receive().expect("goal") {
                goals.push(Seen {
                    seq: g.seq,
                    source_step: g.source_step,
                    instruction_id: g.instruction_id,
                });
            }
            while let Some(a) = self.actions.receive().expect("action") {
                actions.push(Acted {
                    step: a.step,
                    goal_seq: a.goal_seq,
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        (goals, actions)
    }

    /// Collects until a goal matches `wanted` or `limit` passes; returns when it came.
    fn until_goal(&self, limit: Duration, wanted: impl Fn(&Seen) -> bool) -> Option<Duration> {
        let started = Instant::now();
        while started.elapsed() < limit {
            let (goals, _) = self.collect(Duration::from_millis(20));
            if goals.iter().any(&wanted) {
                return Some(started.elapsed());
            }
        }
        None
    }
}

/// Checks a run ended cleanly and left nothing behind; at most `missed_allowed` actions came
/// after their frame's deadline.
fn assert_clean_run(run: &Run, name: &str, missed_allowed: u64) {
    let summary = run.summary.as_ref().expect("summary.json");
    assert!(summary["failure"].is_null(), "{}", run.stderr());
    let episode = run.episode(0);
    let missed = episode["missed_actions"].as_u64().expect("missed_actions");
    assert!(
        missed <= missed_allowed,
        "{missed} missed actions: {episode}"
    );
    assert_eq!(episode["actions_that_lost_their_goal"], 0, "{episode}");
    assert_eq!(episode["goal_producers"], serde_json::json!(["text-prior"]));
    run.assert_nothing_left(name);
    let remote = remote_deployment(name, "gpu");
    let files = Deployment::new(&remote).expect("name").leftover_files();
    assert!(files.is_empty(), "the remote deployment left {files:?}");
}

fn restarts(run: &Run) -> Vec<String> {
    run.episode(0)["restarts"]
        .as_array()
        .expect("restarts")
        .iter()
        .map(|r| r["process"].as_str().unwrap_or("?").to_string())
        .collect()
}

/// The instruction a user gives while the link is down (`coi instruct`'s default id).
const LATER_INSTRUCTION: (u32, &str) = (1_000_000, "drink water");

#[test]
fn acting_goes_on_with_the_last_goal_while_the_link_is_down_and_imagination_resumes() {
    let _lock = pipeline_lock();
    let hosts = TwoHosts::create(&format!("{}d", std::process::id())).expect("network namespaces");
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("link-drop");
    // A lease of 1 s: the 3 s drop ends the zenoh session, and the link must reconnect.
    let real_time = format!("mode = \"real-time\"\nfps = {FPS}");
    let toml = task(&hosts, 900, &real_time, 1000, "");
    let run = start_task(&hosts.launch_local(), dir.path(), &toml, &name);
    let watch = Watch::open(&name);
    assert!(
        watch
            .until_goal(Duration::from_secs(60), |g| g.source_step >= 50)
            .is_some(),
        "no goal came across the link"
    );

    hosts.set_link(false).expect("link down");
    // What was in flight when the link went lands first.
    let (_, before) = watch.collect(Duration::from_millis(300));
    // A new instruction while the link is down: it can only reach the remote imaginator
    // when the link, reconnected, hands it the instruction in force again.
    let (id, text) = LATER_INSTRUCTION;
    let instruct = std::process::Command::new(coi_tests::bin_dir().join("coi"))
        .args([
            "instruct",
            "--deployment",
            &name,
            "--id",
            &id.to_string(),
            text,
        ])
        .status()
        .expect("coi instruct");
    assert!(instruct.success());
    let (goals_while_down, acted_while_down) = watch.collect(Duration::from_secs(3));
    hosts.set_link(true).expect("link up");
    let step_at_up = acted_while_down.last().map_or(0, |a| a.step);
    let back = watch.until_goal(Duration::from_secs(20), |g| {
        g.source_step > step_at_up && g.instruction_id == id
    });
    // Gone before the run ends, so that the run can release its deployment.
    drop(watch);
    let run = run.finish();

    assert!(
        !before.is_empty(),
        "the policy was not acting before the drop"
    );
    assert!(
        goals_while_down.is_empty(),
        "goals crossed a link that was down: {:?}",
        goals_while_down.iter().map(|g| g.seq).collect::<Vec<_>>()
    );
    // 3 s at 50 frames/s: the policy kept acting, on the goal it had.
    assert!(
        acted_while_down.len() as f64 >= 0.8 * 3.0 * FPS,
        "{} actions in 3 s",
        acted_while_down.len()
    );
    let held: std::collections::BTreeSet<u64> =
        acted_while_down.iter().map(|a| a.goal_seq).collect();
    assert_eq!(
        held.len(),
        1,
        "goals acted on while the link was down: {held:?}"
    );
    assert!(!held.contains(&NO_GOAL), "the policy lost its goal");
    let back = back.expect("no imagination for the new instruction after the link came back");
    eprintln!("imagination resumed {back:?} after the link came back");

    // Real time on 2 cores shared with both links: a busy moment may cost an action its 20 ms
    // deadline now and then (CI saw 4 of 900). A policy that waited for the link would miss the
    // whole outage, 150 frames.
    assert_clean_run(&run, &name, MISSED_IN_REAL_TIME);
    assert!(restarts(&run).is_empty(), "restarts: {:?}", restarts(&run));
    // The drop shows in the goal's age: about 3 s of frames acted on one old goal.
    let age = run.episode(0)["goal_age_frames"]["max"]
        .as_f64()
        .expect("age");
    assert!(age >= 2.5 * FPS, "largest goal age {age} frames");
}

#[test]
fn a_killed_remote_imaginator_and_a_killed_remote_link_are_restarted_across_the_link() {
    let _lock = pipeline_lock();
    let hosts = TwoHosts::create(&format!("{}k", std::process::id())).expect("network namespaces");
    let dir = tempfile::tempdir().expect("tempdir");
    let name = deployment("link-kill");
    let kills = coi_tests::faults(&[("imaginator-proc", 500), ("remote-link", 2000)]);
    let toml = task(&hosts, 4000, LOCKSTEP, 10_000, &kills);
    let run = start_task(&hosts.launch_local(), dir.path(), &toml, &name);
    let watch = Watch::open(&name);
    // Each kill is followed by goals imagined from frames after it (and before the next).
    let after_first = watch.until_goal(Duration::from_secs(60), |g| {
        (510..2000).contains(&g.source_step)
    });
    let after_second = watch.until_goal(Duration::from_secs(60), |g| g.source_step > 2010);
    drop(watch);
    let run = run.finish();
    assert!(
        after_first.is_some(),
        "no goal after the imaginator's restart"
    );
    assert!(
        after_second.is_some(),
        "no goal after the remote link's restart"
    );
    assert_clean_run(&run, &name, 0);
    assert_eq!(restarts(&run), ["imaginator-proc", "remote-link"]);
    let first_output = &run.episode(0)["restarts"][0]["first_output_ms"];
    assert!(
        first_output.as_f64().is_some_and(|ms| ms > 0.0),
        "the restarted imaginator's first goal: {first_output}"
    );
}

#[test]
fn after_an_outage_the_link_publishes_only_the_newest_frame_of_its_backlog_and_every_goal() {
    let out = coi_tests::python_json(
        r#"
import json, queue
from coi_plugins import link
class Backlog:
    inbox = queue.SimpleQueue()
b = Backlog()
for item in [("frame", "1"), ("goal", "g1"), ("frame", "2"), ("goal", "g2"), ("frame", "3")]:
    b.inbox.put(item)
print(json.dumps(link.Link.arrivals(b)))
"#,
        &[],
    );
    assert_eq!(
        out,
        serde_json::json!([["goal", "g1"], ["goal", "g2"], ["frame", "3"]])
    );
}
