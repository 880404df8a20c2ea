//! A receiver woken by a wake event of its own gets every sample of its topic, and wakes only
//! when that event is notified, never for the topic's own notifications.

use coi_protocol::payload::{Frame, ProcessKind};
use coi_protocol::{Deployment, FRAME_DUE, Role};

#[test]
fn a_due_woken_receiver_sleeps_through_frames_until_one_is_marked_due() {
    let deployment = Deployment::new(&format!("t{}-due", std::process::id())).expect("name");
    {
        let env = deployment
            .node(Role::Process(ProcessKind::EnvBridge))
            .expect("env node");
        let frames = deployment.sender::<Frame>(&env).expect("sender");
        let due = deployment
            .wake_notifier::<Frame>(&env, FRAME_DUE)
            .expect("notifier");
        let node = deployment
            .node(Role::Process(ProcessKind::Imaginator))
            .expect("imaginator node");
        let imaginator = deployment
            .receiver_woken_by::<Frame>(&node, 1, FRAME_DUE)
            .expect("due receiver");
        let policy = deployment.receiver::<Frame>(&node, 2).expect("receiver");
        frames.update_connections().expect("connect");

        for step in 1..=3 {
            frames.send_with(|f| f.step = step).expect("send");
        }
        assert!(
            policy.drain_events().expect("drain"),
            "frames wake their receivers"
        );
        assert!(
            !imaginator.drain_events().expect("drain"),
            "a frame not marked due woke the imaginator"
        );
        due.notify().expect("notify");
        assert!(imaginator.drain_events().expect("drain"));
        assert!(!policy.drain_events().expect("drain"), "due is not a frame");
        assert_eq!(
            imaginator.latest().expect("latest").map(|f| f.step),
            Some(3),
            "the newest frame is there to take"
        );
        drop((imaginator, policy, node, due, frames, env));
    }
    assert_eq!(deployment.release().ok(), Some(true));
}
