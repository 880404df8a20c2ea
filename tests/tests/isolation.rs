//! Two deployments at once never see each other's samples.

use coi_protocol::payload::Frame;
use coi_protocol::{Deployment, Role};
use coi_recording::Episode;
use coi_tests::{deployment, expert_task, pipeline_lock, run_task};

#[test]
fn a_sample_sent_in_one_deployment_never_reaches_another() {
    let a = Deployment::new(&deployment("iso-a")).expect("a");
    let b = Deployment::new(&deployment("iso-b")).expect("b");
    let node_a = a.node(Role::Probe).expect("node a");
    let node_b = b.node(Role::Probe).expect("node b");
    let sender = a.sender::<Frame>(&node_a).expect("sender");
    let in_a = a.receiver::<Frame>(&node_a, 2).expect("receiver a");
    let in_b = b.receiver::<Frame>(&node_b, 2).expect("receiver b");
    sender.send_with(|f| f.step = 42).expect("send");
    assert_eq!(in_a.receive().expect("receive").map(|s| s.step), Some(42));
    assert!(in_b.receive().expect("receive").is_none());
    drop((sender, in_a, in_b, node_a, node_b));
    for d in [a, b] {
        assert!(d.release().expect("release"), "a node is still alive");
        assert_eq!(d.leftover_files(), Vec::<std::path::PathBuf>::new());
    }
}

#[test]
fn two_pipelines_at_once_each_see_only_their_own_frames() {
    let _lock = pipeline_lock();
    let dirs = [
        tempfile::tempdir().expect("a"),
        tempfile::tempdir().expect("b"),
    ];
    let names = [deployment("pipe-a"), deployment("pipe-b")];
    let tasks = [
        expert_task("pipe-a", 2000, 300, ""),
        expert_task("pipe-b", 2001, 300, ""),
    ];
    let runs = std::thread::scope(|s| {
        let handles: Vec<_> = (0..2)
            .map(|i| {
                let (dir, task, name) = (dirs[i].path(), &tasks[i], &names[i]);
                s.spawn(move || run_task(dir, task, name))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("thread"))
            .collect::<Vec<_>>()
    });
    let mut first_frames = Vec::new();
    for (run, seed) in runs.iter().zip([2000u64, 2001]) {
        assert!(run.output.status.success(), "{}", run.stderr());
        let ep = run.episode(0);
        assert_eq!(ep["seed"], seed);
        // Exactly its own 301 frames: a supervisor that saw the other run's frames would
        // count more (or restart its episode on a foreign step).
        assert!(ep["frames_seen"].as_u64().expect("frames") <= 301, "{ep}");
        assert_eq!(
            run.summary.as_ref().expect("summary")["episodes"]
                .as_array()
                .map(Vec::len),
            Some(1)
        );
        let rec = Episode::load(&run.recordings()[0]).expect("recording");
        assert_eq!(rec.meta.seed, seed);
        assert_eq!(rec.len(), 301);
        assert_eq!(
            rec.action_missed.sum(),
            0,
            "a policy answered the wrong env"
        );
        first_frames.push(rec.frame.index_axis(ndarray::Axis(0), 0).to_owned());
    }
    assert_ne!(
        first_frames[0], first_frames[1],
        "different seeds, different worlds"
    );
}

#[test]
fn leftover_files_sees_a_live_deployment_and_release_clears_it() {
    let d = Deployment::new(&deployment("leftover")).expect("deployment");
    {
        let node = d.node(Role::Probe).expect("node");
        let _sender = d.sender::<Frame>(&node).expect("sender");
        assert!(
            !d.leftover_files().is_empty(),
            "a live service must be visible"
        );
        assert!(
            !d.release().expect("release"),
            "release must refuse while a node lives"
        );
    }
    assert!(d.release().expect("release"));
    assert_eq!(d.leftover_files(), Vec::<std::path::PathBuf>::new());
}
