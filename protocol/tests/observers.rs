//! Outside observers (a foreign client, a probe) fit beside a running deployment: every service
//! has room for two of them beyond the deployment's own subscribers, even while a restarted
//! process still overlaps its SIGKILLed predecessor.

use std::time::Duration;

use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::payload::{Frame, Goal, ProcessKind};
use coi_protocol::{Deployment, Receiver, Role, Topic};

const OBSERVERS: usize = 2;

/// Connects `own` (one node each, as the processes do), a second subscriber for `own[0]` (its
/// restart), and two observers, each on a node of its own; then one sample from `publisher`
/// reaches every one of them, and each observer wakes from a WaitSet of its own.
fn own_subscribers_and_two_observers<T: Topic>(publisher: Role, own: &[Role]) {
    let deployment = Deployment::new(&format!("t{}-observe-{}", std::process::id(), T::SERVICE))
        .expect("deployment name");
    {
        let sender_node = deployment.node(publisher).expect("publisher node");
        let sender = deployment.sender::<T>(&sender_node).expect("sender");

        let roles = own.iter().chain(own.first()).copied();
        let nodes: Vec<_> = roles
            .chain([Role::Probe; OBSERVERS])
            .map(|role| deployment.node(role).expect("node"))
            .collect();
        let receivers: Vec<Receiver<T>> = nodes
            .iter()
            .enumerate()
            .map(|(i, node)| {
                deployment
                    .receiver::<T>(node, T::MAX_BUFFER)
                    .unwrap_or_else(|e| panic!("subscriber {} of {}: {e}", i + 1, nodes.len()))
            })
            .collect();

        sender.update_connections().expect("connect");
        sender.send_with(|_| {}).expect("send");

        let observers = &receivers[receivers.len() - OBSERVERS..];
        for (i, observer) in observers.iter().enumerate() {
            let waitset = WaitSetBuilder::new()
                .create::<ipc::Service>()
                .expect("waitset");
            let guard = waitset.attach_notification(observer).expect("attach");
            let mut woken = false;
            waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        woken |= id.has_event_from(&guard);
                        CallbackProgression::Continue
                    },
                    Duration::from_secs(5),
                )
                .expect("wait");
            assert!(woken, "observer {i} of {} was not woken", T::SERVICE);
            observer.drain_events().expect("drain");
        }
        for (i, receiver) in receivers.iter().enumerate() {
            assert!(
                receiver.receive().expect("receive").is_some(),
                "subscriber {i} of {} got no sample",
                T::SERVICE
            );
        }
    }
    assert!(deployment.release().expect("release"));
    assert_eq!(
        deployment.leftover_files(),
        Vec::<std::path::PathBuf>::new()
    );
}

#[test]
fn frame_has_room_for_two_observers() {
    own_subscribers_and_two_observers::<Frame>(
        Role::Process(ProcessKind::EnvBridge),
        &[
            Role::Process(ProcessKind::Policy),
            Role::Process(ProcessKind::Imaginator),
            Role::Supervisor,
        ],
    );
}

#[test]
fn goal_has_room_for_two_observers() {
    own_subscribers_and_two_observers::<Goal>(
        Role::Process(ProcessKind::Imaginator),
        &[Role::Process(ProcessKind::Policy), Role::Supervisor],
    );
}
