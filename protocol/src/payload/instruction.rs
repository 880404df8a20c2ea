use iceoryx2::prelude::*;

/// Largest instruction text in bytes (UTF-8).
pub const INSTRUCTION_MAX_BYTES: usize = 256;

/// Why an instruction text was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InstructionError {
    /// The text is empty or only whitespace.
    #[error("instruction is empty")]
    Empty,
    /// The text is longer than [`INSTRUCTION_MAX_BYTES`].
    #[error("instruction is {len} bytes, the limit is {INSTRUCTION_MAX_BYTES} bytes of UTF-8")]
    TooLong {
        /// Length of the refused text in bytes.
        len: usize,
    },
    /// The bytes are not valid UTF-8.
    #[error("instruction is not valid UTF-8 (first bad byte at offset {offset})")]
    InvalidUtf8 {
        /// Offset of the first invalid byte.
        offset: usize,
    },
}

/// The natural-language instruction in force, published by the `coi` supervisor on service
/// `coi/instruction` (history 1, so a process that starts late gets the one in force).
///
/// Size 272 bytes, alignment 8.
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("coi::Instruction")]
#[repr(C)]
pub struct Instruction {
    /// Offset 0, `u32`. Instruction id, unique within a run, increasing; 0 is never used.
    pub id: u32,
    /// Offset 4, `u32`. Number of valid bytes in `text`, 1..=256.
    pub len: u32,
    /// Offset 8, `u64`. When it was published, monotonic ns.
    pub published_ns: u64,
    /// Offset 16, `[u8; 256]`. UTF-8 text; bytes at `len..` are 0.
    pub text: [u8; INSTRUCTION_MAX_BYTES],
}

assert_layout!(Instruction, size 272, align 8, {
    id: 0,
    len: 4,
    published_ns: 8,
    text: 16,
});

impl Instruction {
    /// Checks a candidate instruction text: non-empty, at most 256 bytes, valid UTF-8.
    pub fn validate(bytes: &[u8]) -> Result<&str, InstructionError> {
        if bytes.len() > INSTRUCTION_MAX_BYTES {
            return Err(InstructionError::TooLong { len: bytes.len() });
        }
        let text = std::str::from_utf8(bytes).map_err(|e| InstructionError::InvalidUtf8 {
            offset: e.valid_up_to(),
        })?;
        if text.trim().is_empty() {
            return Err(InstructionError::Empty);
        }
        Ok(text)
    }

    /// Writes a validated instruction into `self` (e.g. a loaned sample).
    pub fn fill(
        &mut self,
        id: u32,
        bytes: &[u8],
        published_ns: u64,
    ) -> Result<(), InstructionError> {
        let text = Self::validate(bytes)?;
        self.id = id;
        self.len = text.len() as u32;
        self.published_ns = published_ns;
        self.text = [0; INSTRUCTION_MAX_BYTES];
        self.text[..text.len()].copy_from_slice(text.as_bytes());
        Ok(())
    }

    /// The text, validated again on the receiving side: a peer in another language may have
    /// written anything.
    pub fn text(&self) -> Result<&str, InstructionError> {
        let len = self.len as usize;
        if len > INSTRUCTION_MAX_BYTES {
            return Err(InstructionError::TooLong { len });
        }
        Self::validate(&self.text[..len])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blank() -> Instruction {
        Instruction {
            id: 0,
            len: 0,
            published_ns: 0,
            text: [0; INSTRUCTION_MAX_BYTES],
        }
    }

    #[test]
    fn accepts_and_round_trips_utf8() {
        let mut ins = blank();
        ins.fill(3, "chop a tree 🌲".as_bytes(), 7).expect("valid");
        assert_eq!(ins.text(), Ok("chop a tree 🌲"));
        assert_eq!(ins.id, 3);
    }

    #[test]
    fn refuses_empty_long_and_invalid() {
        let mut ins = blank();
        assert_eq!(ins.fill(1, b"  ", 0), Err(InstructionError::Empty));
        assert_eq!(
            ins.fill(1, &[b'a'; 257], 0),
            Err(InstructionError::TooLong { len: 257 })
        );
        assert!(ins.fill(1, &[b'a'; 256], 0).is_ok());
        assert_eq!(
            ins.fill(1, &[b'o', b'k', 0xff], 0),
            Err(InstructionError::InvalidUtf8 { offset: 2 })
        );
    }

    #[test]
    fn receiver_rechecks_a_corrupt_sample() {
        let mut ins = blank();
        ins.len = 300;
        assert_eq!(ins.text(), Err(InstructionError::TooLong { len: 300 }));
        ins.len = 2;
        ins.text[0] = 0xc3;
        assert!(matches!(
            ins.text(),
            Err(InstructionError::InvalidUtf8 { .. })
        ));
    }
}
