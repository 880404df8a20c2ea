//! The privileged oracle for evaluation: from the current state, the frame the scripted
//! expert reaches `horizon` steps later, made by stepping a copy of the world (the upper
//! bound of what a perfect Imaginator could give a PolicyNet).

use coi_expert::{Expert, ExpertConfig};
use coi_protocol::payload::{FRAME_BYTES, Frame, WorldState};

use crate::crafter::{Crafter, CrafterError};

/// The expert that looks ahead, one per episode: it keeps what it chose across look-aheads
/// (the instruction's origin, its explore target), as the expert acting would. A fresh one per
/// look-ahead would measure "far" from wherever the player stands and send every goal in a
/// new direction.
pub fn oracle_expert() -> Expert {
    Expert::new(ExpertConfig { survival: true })
}

/// Rolls `expert` forward on a copy of `crafter` from `frame`/`state` under `instruction`;
/// writes the last frame into `out` and returns the steps taken (fewer if the copy's episode
/// ends first).
pub fn look_ahead(
    crafter: &Crafter,
    expert: &mut Expert,
    frame: &Frame,
    state: &WorldState,
    instruction: Option<(u32, &str)>,
    horizon: u64,
    out: &mut [u8; FRAME_BYTES],
) -> Result<u64, CrafterError> {
    let fork = crafter.fork()?;
    let mut frame = Box::new(*frame);
    let mut state = Box::new(*state);
    out.copy_from_slice(&frame.pixels);
    for taken in 0..horizon {
        expert.follow(instruction, &state);
        let outcome = fork.step(expert.decide(&state), &mut frame.pixels, &mut state)?;
        frame.step += 1;
        out.copy_from_slice(&frame.pixels);
        if outcome.done {
            return Ok(taken + 1);
        }
    }
    Ok(horizon)
}
