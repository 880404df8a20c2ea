//! What the protocol tests share: a connected goal service between two nodes.

use coi_protocol::iceoryx2::prelude::*;
use coi_protocol::payload::{Goal, ProcessKind};
use coi_protocol::{Deployment, Receiver, Role, Sender};

/// The imaginator's goal sender and the policy's receiver, on nodes of their own, connected.
/// Fields drop in order: ports before the nodes they live on.
pub struct GoalLink {
    pub sender: Sender<Goal>,
    pub goals: Receiver<Goal>,
    _nodes: (Node<ipc::Service>, Node<ipc::Service>),
}

impl GoalLink {
    /// Opens it in `deployment`, the receiver buffering `buffer` goals.
    pub fn open(deployment: &Deployment, buffer: usize) -> Self {
        let sender_node = deployment
            .node(Role::Process(ProcessKind::Imaginator))
            .expect("publisher node");
        let sender = deployment.sender::<Goal>(&sender_node).expect("sender");
        let node = deployment
            .node(Role::Process(ProcessKind::Policy))
            .expect("subscriber node");
        let goals = deployment
            .receiver::<Goal>(&node, buffer)
            .expect("receiver");
        sender.update_connections().expect("connect");
        Self {
            sender,
            goals,
            _nodes: (sender_node, node),
        }
    }
}
