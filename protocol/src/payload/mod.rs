//! Every payload of a deployment, one file each.
//!
//! All payloads are plain `#[repr(C)]` structs of integers, floats and fixed arrays: every bit
//! pattern is valid, there are no pointers, and the layout is the C layout of the fields in
//! declaration order. A process in another language joins by declaring the same struct (e.g. a
//! Python `ctypes.Structure` whose `type_name()` returns the `#[type_name]` shown on each type).
//! All integers are little-endian (the machine's), all timestamps are
//! [`crate::clock::monotonic_ns`].

mod action;
mod frame;
mod goal;
mod imagination;
mod instruction;
mod oracle;
mod status;
mod tick;
mod world_state;

pub use action::{Action, ActionSource, NO_GOAL, NUM_ACTIONS};
pub use frame::{FRAME_BYTES, FRAME_CHANNELS, FRAME_HEIGHT, FRAME_WIDTH, Frame};
pub use goal::{GOAL_MAX_DIM, Goal, GoalProducer};
pub use imagination::Imagination;
pub use instruction::{INSTRUCTION_MAX_BYTES, Instruction, InstructionError};
pub use oracle::OracleFrame;
pub use status::{ProcessKind, ProcessState, STATUS_MESSAGE_BYTES, Status};
pub use tick::Tick;
pub use world_state::{ACHIEVEMENTS, INVENTORY_ITEMS, SEMANTIC_SIZE, WorldState, semantic};
