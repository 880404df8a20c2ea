use iceoryx2::prelude::*;

/// The supervisor has handled a step: any instruction switch it decided on that step's state
/// is already published. Sent by `coi` on service `coi/tick` when the run keeps the schedule in
/// step with the env (`sync_schedule`); env-bridge then waits for it before the next step, so
/// switches land on the same step in every run.
///
/// Size 16 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Tick")]
#[repr(C)]
pub struct Tick {
    /// Offset 0, `u64`. Episode of the handled frame.
    pub episode: u64,
    /// Offset 8, `u64`. Step of the handled frame.
    pub step: u64,
}

assert_layout!(Tick, size 16, align 8, {
    episode: 0,
    step: 8,
});
