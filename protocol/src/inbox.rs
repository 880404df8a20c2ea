//! The instruction in force, from a receiver that checks every sample it gets.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;

use crate::payload::Instruction;
use crate::ports::{PortError, Receiver};

/// Instructions kept for lookup by id, so that a frame can be paired with the instruction it
/// was rendered under even when a newer one has arrived since.
const RECENT: usize = 16;

/// Keeps the newest valid instructions; invalid ones are refused and reported. Interior
/// mutability: the inbox sits among ports that a WaitSet borrows for the whole loop.
#[derive(Debug)]
pub struct InstructionInbox {
    receiver: Receiver<Instruction>,
    recent: RefCell<VecDeque<(u32, String)>>,
    refused: Cell<u64>,
}

impl InstructionInbox {
    /// An inbox on `receiver`, with no instruction yet.
    pub fn new(receiver: Receiver<Instruction>) -> Self {
        Self {
            receiver,
            recent: RefCell::new(VecDeque::new()),
            refused: Cell::new(0),
        }
    }

    /// The receiver, to attach to a WaitSet.
    pub fn receiver(&self) -> &Receiver<Instruction> {
        &self.receiver
    }

    /// Takes every pending instruction. Returns one message per refused sample ("instruction
    /// <id>: <why>"), which the caller reports as a refusal in its status.
    pub fn poll(&self) -> Result<Vec<String>, PortError> {
        self.receiver.drain_events()?;
        let mut refusals = Vec::new();
        while let Some(ins) = self.receiver.receive()? {
            match ins.text() {
                Ok(text) => {
                    let mut recent = self.recent.borrow_mut();
                    if recent.len() == RECENT {
                        recent.pop_front();
                    }
                    recent.push_back((ins.id, text.to_string()));
                }
                Err(e) => {
                    self.refused.set(self.refused.get() + 1);
                    refusals.push(format!("instruction {}: {e}", ins.id));
                }
            }
        }
        Ok(refusals)
    }

    /// The newest instruction: (id, text).
    pub fn current(&self) -> Option<(u32, String)> {
        self.recent.borrow().back().cloned()
    }

    /// Id of the newest instruction.
    pub fn current_id(&self) -> Option<u32> {
        self.recent.borrow().back().map(|(id, _)| *id)
    }

    /// The instruction a frame was rendered under (`Frame::instruction_id`), if it is among
    /// the recent ones; else the newest (the env may not have had any yet).
    pub fn for_frame(&self, instruction_id: u32) -> Option<(u32, String)> {
        let recent = self.recent.borrow();
        recent
            .iter()
            .rev()
            .find(|(id, _)| *id == instruction_id)
            .or(recent.back())
            .cloned()
    }

    /// How many samples were refused so far.
    pub fn refused(&self) -> u64 {
        self.refused.get()
    }
}
