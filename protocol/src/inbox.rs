//! The instruction in force, from a receiver that checks every sample it gets.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;

use crate::heartbeat::{Counters, Heartbeat};
use crate::payload::{Instruction, ProcessState};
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

    /// Takes every pending instruction and reports each refused sample on `heartbeat` as a
    /// refusal ("instruction <id>: <why>"), with `counters` and the inbox's refusal count.
    pub fn receive(&self, heartbeat: &Heartbeat, counters: Counters) -> Result<(), PortError> {
        for refusal in self.poll()? {
            let counters = Counters {
                refused: self.refused(),
                ..counters
            };
            heartbeat.refusal(ProcessState::Running, &counters, &refusal)?;
        }
        Ok(())
    }

    fn poll(&self) -> Result<Vec<String>, PortError> {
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
