//! Every payload of a deployment, one file each.
//!
//! All payloads are plain `#[repr(C)]` structs of integers, floats and fixed arrays: every bit
//! pattern is valid, there are no pointers, and the layout is the C layout of the fields in
//! declaration order. A process in another language joins by declaring the same struct (e.g. a
//! Python `ctypes.Structure` whose `type_name()` returns the `#[type_name]` shown on each type).
//! All integers are little-endian (the machine's), all timestamps are
//! [`crate::clock::monotonic_ns`].
//!
//! Each type states its size and alignment, and each field its byte offset and type ("Offset 8,
//! `u64`."); `docs/payloads.md` repeats them as the reference for foreign clients. The build
//! fails if the numbers here drift from the real layout, and `tests/payload_layout.rs` fails if
//! either document does.

/// Fails the build unless `$ty` has the documented size, alignment and field offsets, so the
/// docs a foreign client builds its struct from cannot drift from the layout.
macro_rules! assert_layout {
    ($ty:ident, size $size:expr, align $align:expr, { $($field:ident: $offset:expr),* $(,)? }) => {
        const _: () = {
            assert!(
                core::mem::size_of::<$ty>() == $size,
                concat!(stringify!($ty), ": size differs from its docs")
            );
            assert!(
                core::mem::align_of::<$ty>() == $align,
                concat!(stringify!($ty), ": alignment differs from its docs")
            );
            $(assert!(
                core::mem::offset_of!($ty, $field) == $offset,
                concat!(stringify!($ty), "::", stringify!($field), ": offset differs from its docs")
            );)*
        };
    };
}

mod action;
mod frame;
mod goal;
mod imagination;
mod instruction;
mod oracle;
mod status;
mod tick;
mod world_state;

pub use action::{ACTION_NAMES, Action, ActionSource, NO_GOAL, NUM_ACTIONS, actions};
pub use frame::{FRAME_BYTES, FRAME_CHANNELS, FRAME_HEIGHT, FRAME_WIDTH, Frame};
pub use goal::{GOAL_MAX_DIM, Goal, GoalProducer};
pub use imagination::Imagination;
pub use instruction::{INSTRUCTION_MAX_BYTES, Instruction, InstructionError};
pub use oracle::OracleFrame;
pub use status::{MessageKind, ProcessKind, ProcessState, STATUS_MESSAGE_BYTES, Status};
pub use tick::Tick;
pub use world_state::{ACHIEVEMENTS, INVENTORY_ITEMS, SEMANTIC_SIZE, WorldState, semantic};
