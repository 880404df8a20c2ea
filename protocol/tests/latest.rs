//! `Receiver::latest` while the caller still holds a sample of the same service: policy-proc
//! keeps the goal in force borrowed while it takes the next one, and imaginator-proc keeps the
//! frame it imagined from while it looks for a newer one. With two or more samples pending,
//! holding both the kept sample and the older pending one exceeds iceoryx2's two borrowed
//! samples per subscriber (policy-proc died of `ExceedsMaxBorrows` at a goal every 2 frames).

mod common;

use coi_protocol::payload::Goal;
use coi_protocol::{Deployment, Topic};

#[test]
fn the_newest_of_several_pending_samples_arrives_while_one_is_held() {
    let deployment = Deployment::new(&format!("t{}-latest", std::process::id())).expect("name");
    {
        let common::GoalLink { sender, goals, .. } =
            &common::GoalLink::open(&deployment, Goal::MAX_BUFFER);

        sender.send_with(|g| g.seq = 1).expect("send");
        let held = goals.latest().expect("latest").expect("the first goal");
        assert_eq!(held.seq, 1);
        for round in 0..3u64 {
            let pending = Goal::MAX_BUFFER as u64;
            let first = 2 + round * pending;
            for seq in first..first + pending {
                sender.send_with(|g| g.seq = seq).expect("send");
            }
            let newest = goals
                .latest()
                .unwrap_or_else(|e| panic!("round {round}: {e}"))
                .expect("a pending goal");
            assert_eq!(newest.seq, first + pending - 1, "round {round}");
            assert!(goals.latest().expect("latest").is_none(), "round {round}");
        }
        assert_eq!(held.seq, 1, "the held sample stays valid");
    }
    assert!(deployment.release().expect("release"));
    assert_eq!(
        deployment.leftover_files(),
        Vec::<std::path::PathBuf>::new()
    );
}
