//! One deployment = one iceoryx2 prefix: two runs (or two tests) never see each other.

use std::path::PathBuf;

use iceoryx2::prelude::*;

use crate::ports::{PortError, Receiver, Sender, WakeNotifier};
use crate::topic::Topic;

/// Environment variable through which the supervisor hands the deployment name to children.
pub const DEPLOYMENT_ENV: &str = "COI_DEPLOYMENT";

/// Why a deployment or its node could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum DeploymentError {
    /// The name has characters outside `[A-Za-z0-9_-]` or is not 1..=40 long.
    #[error("deployment name {0:?} must be 1 to 40 characters of A-Z, a-z, 0-9, '_' or '-'")]
    BadName(String),
    /// `COI_DEPLOYMENT` is not set.
    #[error("environment variable {DEPLOYMENT_ENV} is not set (the coi supervisor sets it)")]
    Unset,
    /// iceoryx2 refused to create the node.
    #[error("creating iceoryx2 node {node:?}: {detail}")]
    Node {
        /// Node name.
        node: String,
        /// iceoryx2's error.
        detail: String,
    },
    /// A port could not be opened.
    #[error(transparent)]
    Port(#[from] PortError),
    /// The registry of deployment owners could not be written.
    #[error("registering the deployment in {path}: {detail}")]
    Registry {
        /// The registry folder.
        path: PathBuf,
        /// The I/O error.
        detail: String,
    },
}

/// The role a node plays, which names the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// One of the three worker processes.
    Process(crate::payload::ProcessKind),
    /// The `coi` supervisor.
    Supervisor,
    /// A test or benchmark probe.
    Probe,
    /// A read-only outside observer (`coi watch`).
    Observer,
}

impl Role {
    fn node_name(self) -> &'static str {
        match self {
            Role::Process(kind) => kind.name(),
            Role::Supervisor => "coi",
            Role::Probe => "probe",
            Role::Observer => "observer",
        }
    }
}

/// A named deployment: its iceoryx2 configuration and the way every process opens ports.
#[derive(Debug, Clone)]
pub struct Deployment {
    name: String,
    config: Config,
}

impl Deployment {
    /// A deployment whose iceoryx2 files all start with `coi_<name>_`.
    pub fn new(name: &str) -> Result<Self, DeploymentError> {
        let valid = (1..=40).contains(&name.len())
            && name
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !valid {
            return Err(DeploymentError::BadName(name.to_string()));
        }
        let mut config = Config::default();
        config.global.prefix = FileName::new(Self::prefix_of(name).as_bytes())
            .map_err(|_| DeploymentError::BadName(name.to_string()))?;
        Ok(Self {
            name: name.to_string(),
            config,
        })
    }

    /// The deployment named by `COI_DEPLOYMENT`.
    pub fn from_env() -> Result<Self, DeploymentError> {
        let name = std::env::var(DEPLOYMENT_ENV).map_err(|_| DeploymentError::Unset)?;
        Self::new(&name)
    }

    pub(crate) fn prefix_of(name: &str) -> String {
        format!("coi_{name}_")
    }

    /// The deployment's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The iceoryx2 configuration (for `Node::list` and cleanup).
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Creates this process's node. Node creation also removes the resources of dead nodes.
    pub fn node(&self, role: Role) -> Result<Node<ipc::Service>, DeploymentError> {
        let node_name = role.node_name();
        let fail = |e: &dyn core::fmt::Debug| DeploymentError::Node {
            node: node_name.to_string(),
            detail: format!("{e:?}"),
        };
        let name = NodeName::new(node_name).map_err(|e| fail(&e))?;
        NodeBuilder::new()
            .name(&name)
            .config(&self.config)
            .create::<ipc::Service>()
            .map_err(|e| fail(&e))
    }

    /// Opens (or creates) `T`'s service and a sender on it.
    pub fn sender<T: Topic>(&self, node: &Node<ipc::Service>) -> Result<Sender<T>, PortError> {
        let name = service_name::<T>()?;
        let pubsub = open_pubsub::<T>(node, &name, Open::OrCreate)?;
        let event = open_event::<T>(node, &name, Open::OrCreate)?;
        let publisher = pubsub
            .publisher_builder()
            .create()
            .map_err(|e| PortError::new("create publisher", T::SERVICE, e))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| PortError::new("create notifier", T::SERVICE, e))?;
        Ok(Sender::new(publisher, notifier, pubsub))
    }

    /// Opens (or creates) `T`'s service and a receiver that buffers up to `buffer` samples
    /// (at most `T::MAX_BUFFER`; the oldest is overwritten).
    pub fn receiver<T: Topic>(
        &self,
        node: &Node<ipc::Service>,
        buffer: usize,
    ) -> Result<Receiver<T>, PortError> {
        self.open_receiver(node, buffer, Open::OrCreate, T::SERVICE)
    }

    /// A receiver of `T`'s samples that `T`'s own notifications do not wake: it wakes on the
    /// event service `coi/<wake>` (sized as `T`'s), which a sender notifies for the samples
    /// that receiver is due to take ([`Self::wake_notifier`]).
    pub fn receiver_woken_by<T: Topic>(
        &self,
        node: &Node<ipc::Service>,
        buffer: usize,
        wake: &'static str,
    ) -> Result<Receiver<T>, PortError> {
        self.open_receiver(node, buffer, Open::OrCreate, wake)
    }

    /// A notifier on the event service `coi/<wake>` that [`Self::receiver_woken_by`] receivers
    /// of `T` wake on.
    pub fn wake_notifier<T: Topic>(
        &self,
        node: &Node<ipc::Service>,
        wake: &'static str,
    ) -> Result<WakeNotifier, PortError> {
        let event = open_event::<T>(node, &event_name(wake)?, Open::OrCreate)?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| PortError::new("create notifier", wake, e))?;
        Ok(WakeNotifier::new(notifier, wake))
    }

    /// A receiver on `T`'s service only if the deployment has created it already: an outside
    /// observer (`coi watch`) must not create the services of a deployment not yet started.
    pub fn observer<T: Topic>(
        &self,
        node: &Node<ipc::Service>,
        buffer: usize,
    ) -> Result<Receiver<T>, PortError> {
        self.open_receiver(node, buffer, Open::Existing, T::SERVICE)
    }

    fn open_receiver<T: Topic>(
        &self,
        node: &Node<ipc::Service>,
        buffer: usize,
        open: Open,
        wake: &'static str,
    ) -> Result<Receiver<T>, PortError> {
        let pubsub = open_pubsub::<T>(node, &service_name::<T>()?, open)?;
        // The topic's own event service, or a wake event of its own (`coi/<wake>`).
        let event = open_event::<T>(node, &event_name(wake)?, open)?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, T::MAX_BUFFER))
            .create()
            .map_err(|e| PortError::new("create subscriber", T::SERVICE, e))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(|e| PortError::new("create listener", wake, e))?;
        Ok(Receiver::new(subscriber, listener, pubsub))
    }

    /// Counts this deployment's nodes as (alive, dead), removing the stale resources of every
    /// dead node it finds (a SIGKILLed process leaves them behind).
    pub fn reap_dead_nodes(&self) -> Result<(usize, usize), DeploymentError> {
        let mut alive = 0;
        let mut dead = Vec::new();
        Node::<ipc::Service>::list(&self.config, |state| {
            match state {
                NodeState::Alive(_) => alive += 1,
                NodeState::Dead(view) => dead.push(view),
                NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
            }
            CallbackProgression::Continue
        })
        .map_err(|e| DeploymentError::Node {
            node: "(list)".into(),
            detail: format!("{e:?}"),
        })?;
        let reaped = dead.len();
        for view in dead {
            // Another process may be cleaning the same node at this moment; either way it goes.
            let _ = view.try_remove_stale_resources();
        }
        Ok((alive, reaped))
    }

    /// After the last process of the deployment exited: removes what dead nodes left and
    /// iceoryx2's persistent per-prefix node counter, so nothing of the deployment remains.
    /// Returns false (and removes nothing shared) while any node is still alive.
    pub fn release(&self) -> Result<bool, DeploymentError> {
        let (alive, _) = self.reap_dead_nodes()?;
        if alive > 0 {
            return Ok(false);
        }
        // SAFETY: the prefix belongs to this deployment alone and no node of it is alive, which
        // is the precondition for removing the global management segment.
        unsafe {
            let _ = iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config);
        }
        // A node killed while it was being created leaves records that iceoryx2 lists neither
        // as alive nor as dead. With no node alive, whatever of the prefix remains is garbage,
        // except the files of a deployment whose name extends this one (`a` and `a_b` share
        // the prefix `coi_a_`).
        let longer: Vec<String> = crate::registry::registered_names()
            .into_iter()
            .filter(|other| other.starts_with(&format!("{}_", self.name)))
            .map(|other| Self::prefix_of(&other))
            .collect();
        for file in self.leftover_files() {
            let name = file.file_name().map(|f| f.to_string_lossy().into_owned());
            if !name.is_some_and(|f| longer.iter().any(|p| f.starts_with(p))) {
                let _ = std::fs::remove_file(file);
            }
        }
        Ok(true)
    }

    /// Files of this deployment still present in `/dev/shm` and iceoryx2's root folder
    /// (service and node records): after a clean run, none.
    pub fn leftover_files(&self) -> Vec<PathBuf> {
        let prefix = Self::prefix_of(&self.name);
        let root = PathBuf::from(self.config.global.root_path().to_string());
        let mut found = Vec::new();
        for dir in [PathBuf::from("/dev/shm"), root] {
            collect_prefixed(dir, &prefix, &mut found);
        }
        found
    }
}

fn collect_prefixed(dir: PathBuf, prefix: &str, found: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if entry.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path);
        } else if entry.file_type().is_ok_and(|t| t.is_dir()) {
            collect_prefixed(path, prefix, found);
        }
    }
}

fn event_name(wake: &'static str) -> Result<ServiceName, PortError> {
    ServiceName::new(&format!("coi/{wake}")).map_err(|e| PortError::new("name service", wake, e))
}

fn service_name<T: Topic>() -> Result<ServiceName, PortError> {
    ServiceName::new(&format!("coi/{}", T::SERVICE))
        .map_err(|e| PortError::new("name service", T::SERVICE, e))
}

/// Nodes per service: the three workers, a restarted overlap of each, the supervisor, and five
/// more for probes and outside observers (each observer is a node of its own).
const MAX_NODES: usize = 12;

/// Whether opening a service may create it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Open {
    OrCreate,
    Existing,
}

fn open_pubsub<T: Topic>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    open: Open,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    PortError,
> {
    let builder = node
        .service_builder(name)
        .publish_subscribe::<T>()
        .history_size(T::HISTORY)
        .subscriber_max_buffer_size(T::MAX_BUFFER)
        .max_publishers(T::MAX_PUBLISHERS)
        .max_subscribers(T::MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES);
    let what = "open publish-subscribe service";
    match open {
        Open::OrCreate => builder
            .open_or_create()
            .map_err(|e| PortError::new(what, T::SERVICE, e)),
        Open::Existing => builder
            .open()
            .map_err(|e| PortError::new(what, T::SERVICE, e)),
    }
}

fn open_event<T: Topic>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    open: Open,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, PortError> {
    let builder = node
        .service_builder(name)
        .event()
        .max_notifiers(T::MAX_PUBLISHERS)
        .max_listeners(T::MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES);
    let what = "open event service";
    match open {
        Open::OrCreate => builder
            .open_or_create()
            .map_err(|e| PortError::new(what, T::SERVICE, e)),
        Open::Existing => builder
            .open()
            .map_err(|e| PortError::new(what, T::SERVICE, e)),
    }
}
