use iceoryx2::prelude::*;

/// Bytes of the free-text message in a [`Status`].
pub const STATUS_MESSAGE_BYTES: usize = 128;

/// Which process sent a status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ProcessKind {
    /// env-bridge: Crafter and the recorder.
    EnvBridge = 1,
    /// policy-proc: acts on every frame.
    Policy = 2,
    /// imaginator-proc: produces goals.
    Imaginator = 3,
    /// The link's end on the acting host: carries services to a remote host over zenoh.
    Link = 4,
    /// The link's end on the remote host the imaginator runs on.
    RemoteLink = 5,
}

impl ProcessKind {
    /// All kinds, in start order.
    pub const ALL: [ProcessKind; 5] = [
        Self::EnvBridge,
        Self::Policy,
        Self::Imaginator,
        Self::Link,
        Self::RemoteLink,
    ];

    /// Decodes the `u32` stored in [`Status::process`].
    pub fn from_u32(value: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == value)
    }

    /// The kind whose [`name`](Self::name) is `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The binary and node name of this process.
    pub fn name(self) -> &'static str {
        match self {
            Self::EnvBridge => "env-bridge",
            Self::Policy => "policy-proc",
            Self::Imaginator => "imaginator-proc",
            Self::Link => "link",
            Self::RemoteLink => "remote-link",
        }
    }
}

/// Lifecycle state of a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ProcessState {
    /// Ports open, work not started (e.g. loading a model).
    Starting = 1,
    /// Working.
    Running = 2,
    /// Finished its work (env-bridge: all episodes done) and about to exit.
    Finished = 3,
    /// Refused its input or failed; `message` says why.
    Failed = 4,
}

impl ProcessState {
    /// Decodes the `u32` stored in [`Status::state`].
    pub fn from_u32(value: u32) -> Option<Self> {
        [Self::Starting, Self::Running, Self::Finished, Self::Failed]
            .into_iter()
            .find(|s| *s as u32 == value)
    }

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Starting => "starting",
            Self::Running => "running",
            Self::Finished => "finished",
            Self::Failed => "failed",
        }
    }
}

/// What [`Status::message`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum MessageKind {
    /// No message.
    None = 0,
    /// What the process is doing or why it stopped (e.g. "loading the PolicyNet").
    Note = 1,
    /// An input was refused; the message says which and why (one per refused input).
    Refusal = 2,
}

impl MessageKind {
    /// Decodes the `u32` stored in [`Status::message_kind`].
    pub fn from_u32(value: u32) -> Option<Self> {
        [Self::None, Self::Note, Self::Refusal]
            .into_iter()
            .find(|k| *k as u32 == value)
    }
}

/// Heartbeat of one process, on service `coi/status`; sent about every 250 ms and whenever
/// something noteworthy happens (an episode ends, an input is refused).
///
/// Size 208 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Status")]
#[repr(C)]
pub struct Status {
    /// Offset 0, `u64`. When sent, monotonic ns.
    pub sent_ns: u64,
    /// Offset 8, `u64`. Current episode (env-bridge) or episode of the newest frame seen (others).
    pub episode: u64,
    /// Offset 16, `u64`. Newest frame step handled.
    pub step: u64,
    /// Offset 24, `u64`. Frames handled since the process started.
    pub frames: u64,
    /// Offset 32, `u64`. Outputs since start: frames sent, actions sent or goals published.
    pub outputs: u64,
    /// Offset 40, `u64`. Frames since start whose action missed its deadline (a noop was
    /// applied): counted by env-bridge, 0 in the others.
    pub missed_deadlines: u64,
    /// Offset 48, `u64`. Inputs refused since start (an instruction whose text is not valid
    /// UTF-8 or too long), by whichever process received them.
    pub refused: u64,
    /// Offset 56, `u32`. [`ProcessKind`] as `u32`.
    pub process: u32,
    /// Offset 60, `u32`. [`ProcessState`] as `u32`.
    pub state: u32,
    /// Offset 64, `u32`. Operating-system process id.
    pub pid: u32,
    /// Offset 68, `u32`. [`MessageKind`] of `message` as `u32`.
    pub message_kind: u32,
    /// Offset 72, `u32`. Number of valid bytes in `message`.
    pub message_len: u32,
    /// Offset 76, `u32`. Zero; keeps `message` 8-aligned and the struct free of padding.
    pub reserved: u32,
    /// Offset 80, `[u8; 128]`. UTF-8 message of kind `message_kind`; may be cut at a byte
    /// boundary that is not a char boundary, so decode lossily.
    pub message: [u8; STATUS_MESSAGE_BYTES],
}

assert_layout!(Status, size 208, align 8, {
    sent_ns: 0,
    episode: 8,
    step: 16,
    frames: 24,
    outputs: 32,
    missed_deadlines: 40,
    refused: 48,
    process: 56,
    state: 60,
    pid: 64,
    message_kind: 68,
    message_len: 72,
    reserved: 76,
    message: 80,
});

impl Status {
    /// Sets the message and its kind ([`MessageKind::None`] for an empty text), cut to
    /// [`STATUS_MESSAGE_BYTES`].
    pub fn set_message(&mut self, kind: MessageKind, text: &str) {
        self.message_kind = if text.is_empty() {
            MessageKind::None
        } else {
            kind
        } as u32;
        let bytes = text.as_bytes();
        let len = bytes.len().min(STATUS_MESSAGE_BYTES);
        self.message = [0; STATUS_MESSAGE_BYTES];
        self.message[..len].copy_from_slice(&bytes[..len]);
        self.message_len = len as u32;
    }

    /// The message, lossily decoded.
    pub fn message(&self) -> String {
        let len = (self.message_len as usize).min(STATUS_MESSAGE_BYTES);
        String::from_utf8_lossy(&self.message[..len]).into_owned()
    }
}
