//! The instruction in force, from a receiver that checks every sample it gets.

use std::cell::{Cell, RefCell};

use crate::payload::Instruction;
use crate::ports::{PortError, Receiver};

/// Keeps the newest valid instruction; invalid ones are refused and reported. Interior
/// mutability: the inbox sits among ports that a WaitSet borrows for the whole loop.
#[derive(Debug)]
pub struct InstructionInbox {
    receiver: Receiver<Instruction>,
    current: RefCell<Option<(u32, String)>>,
    refused: Cell<u64>,
}

impl InstructionInbox {
    /// An inbox on `receiver`, with no instruction yet.
    pub fn new(receiver: Receiver<Instruction>) -> Self {
        Self {
            receiver,
            current: RefCell::new(None),
            refused: Cell::new(0),
        }
    }

    /// The receiver, to attach to a WaitSet.
    pub fn receiver(&self) -> &Receiver<Instruction> {
        &self.receiver
    }

    /// Takes every pending instruction. Returns one message per refused sample ("refused
    /// instruction <id>: <why>"), which the caller reports in its status.
    pub fn poll(&self) -> Result<Vec<String>, PortError> {
        self.receiver.drain_events()?;
        let mut refusals = Vec::new();
        while let Some(ins) = self.receiver.receive()? {
            match ins.text() {
                Ok(text) => *self.current.borrow_mut() = Some((ins.id, text.to_string())),
                Err(e) => {
                    self.refused.set(self.refused.get() + 1);
                    refusals.push(format!("refused instruction {}: {e}", ins.id));
                }
            }
        }
        Ok(refusals)
    }

    /// The instruction in force: (id, text).
    pub fn current(&self) -> Option<(u32, String)> {
        self.current.borrow().clone()
    }

    /// Id of the instruction in force.
    pub fn current_id(&self) -> Option<u32> {
        self.current.borrow().as_ref().map(|(id, _)| *id)
    }

    /// How many samples were refused so far.
    pub fn refused(&self) -> u64 {
        self.refused.get()
    }
}
