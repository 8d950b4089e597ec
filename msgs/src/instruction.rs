//! `Instruction`: a natural-language command for DAJI-Flow.

use crate::ros::StringMsg;
use crate::{impl_message, read_fixed_str, Header, Message, ZeroCopySend};

/// Longest instruction text, in UTF-8 bytes. Longer text is refused, never cut.
pub const MAX_INSTRUCTION_BYTES: usize = 1024;

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/Instruction/v1")]
pub struct Instruction {
    pub header: Header,
    /// Unique per instruction; chunks and executed intents carry it.
    pub id: u64,
    /// Number of valid bytes in `text`.
    pub len: u32,
    pub reserved: u32,
    pub text: [u8; MAX_INSTRUCTION_BYTES],
}
impl_message!(
    Instruction,
    "daji/Instruction/v1",
    kind = 5,
    version = 1,
    queue = 16,
    history = 1
);

/// Why a text cannot be an instruction.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum InstructionError {
    Empty,
    TooLong { bytes: usize },
    ControlCharacter { at: usize },
    InvalidUtf8,
}

impl std::fmt::Display for InstructionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Empty => write!(f, "instruction is empty (only whitespace)"),
            Self::TooLong { bytes } => write!(
                f,
                "instruction is {bytes} bytes of UTF-8, the maximum is {MAX_INSTRUCTION_BYTES}"
            ),
            Self::ControlCharacter { at } => {
                write!(f, "instruction has a control character at byte {at}")
            }
            Self::InvalidUtf8 => write!(f, "instruction is not valid UTF-8"),
        }
    }
}
impl std::error::Error for InstructionError {}

impl Instruction {
    /// Builds an instruction; text is trimmed, must be non-empty, at most
    /// [`MAX_INSTRUCTION_BYTES`] and free of control characters (newlines and tabs are allowed).
    pub fn new(id: u64, text: &str, seq: u64, stamp_ns: u64) -> Result<Self, InstructionError> {
        let t = text.trim();
        if t.is_empty() {
            return Err(InstructionError::Empty);
        }
        if t.len() > MAX_INSTRUCTION_BYTES {
            return Err(InstructionError::TooLong { bytes: t.len() });
        }
        if let Some((at, _)) = t
            .char_indices()
            .find(|(_, c)| c.is_control() && !matches!(c, '\n' | '\t'))
        {
            return Err(InstructionError::ControlCharacter { at });
        }
        let mut m = Self::zeroed();
        m.header = Header::new::<Self>(seq, stamp_ns);
        m.id = id;
        m.len = t.len() as u32;
        m.text[..t.len()].copy_from_slice(t.as_bytes());
        Ok(m)
    }

    /// The text; fails on a corrupt length or invalid UTF-8 (possible only from a foreign writer).
    pub fn text(&self) -> Result<&str, InstructionError> {
        let n = self.len as usize;
        if n > MAX_INSTRUCTION_BYTES {
            return Err(InstructionError::TooLong { bytes: n });
        }
        std::str::from_utf8(&self.text[..n]).map_err(|_| InstructionError::InvalidUtf8)
    }

    /// ROS 2 mapping: `std_msgs/String` on `/daji/instruction`.
    pub fn to_ros(&self) -> StringMsg {
        StringMsg {
            data: self
                .text()
                .map(str::to_owned)
                .unwrap_or_else(|_| read_fixed_str(&self.text)),
        }
    }

    /// Lossless ROS 2 mapping: `daji_msgs/Instruction` (bags, replay).
    pub fn to_daji_ros(&self) -> crate::ros::InstructionMsg {
        crate::ros::InstructionMsg {
            header: crate::ros::std_header(&self.header),
            format: self.header.format,
            seq: self.header.seq,
            id: self.id,
            text: self.to_ros().data,
        }
    }

    /// Inverse of [`Self::to_daji_ros`]; the text must pass [`Self::new`]'s rule.
    pub fn from_daji_ros(
        m: &crate::ros::InstructionMsg,
    ) -> Result<Self, crate::ros::RosConversionError> {
        let h = crate::ros::daji_header::<Self>(&m.header, m.format, m.seq)?;
        let mut i = Self::new(m.id, &m.text, h.seq, h.stamp_ns)
            .map_err(|e| crate::ros::RosConversionError(e.to_string()))?;
        i.header = h;
        Ok(i)
    }

    /// Inverse of [`Self::to_ros`]; the id and stamp are assigned by the receiver.
    pub fn from_ros(
        m: &StringMsg,
        id: u64,
        seq: u64,
        stamp_ns: u64,
    ) -> Result<Self, InstructionError> {
        Self::new(id, &m.data, seq, stamp_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn valid_text_roundtrips() {
        let i = Instruction::new(3, "  walk in a circle ", 0, 5).unwrap();
        assert_eq!(i.text().unwrap(), "walk in a circle");
        assert_eq!(i.to_ros().data, "walk in a circle");
        let back = Instruction::from_ros(&i.to_ros(), 3, 0, 5).unwrap();
        assert_eq!(back, i);
    }

    #[test]
    fn bad_text_is_refused_with_reason() {
        assert_eq!(
            Instruction::new(0, "   ", 0, 0).unwrap_err(),
            InstructionError::Empty
        );
        let long = "a".repeat(MAX_INSTRUCTION_BYTES + 1);
        assert_eq!(
            Instruction::new(0, &long, 0, 0).unwrap_err(),
            InstructionError::TooLong { bytes: 1025 }
        );
        assert!(Instruction::new(0, &"é".repeat(512), 0, 0).is_ok());
        assert_eq!(
            Instruction::new(0, "wave\u{7}", 0, 0).unwrap_err(),
            InstructionError::ControlCharacter { at: 4 }
        );
        let mut i = Instruction::new(0, "ok", 0, 0).unwrap();
        i.text[0] = 0xff;
        assert_eq!(i.text().unwrap_err(), InstructionError::InvalidUtf8);
        i.len = 5000;
        assert!(i.text().is_err());
    }
}
