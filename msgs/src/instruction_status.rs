//! `InstructionStatus`: what DAJI-Flow made of an instruction, for whoever sent it: understood
//! (as which behaviour, how surely) or not, and from which robot frame it took effect.

use crate::ros::StringMsg;
use crate::{impl_message, read_fixed_str, write_fixed_str, Header, ZeroCopySend};

/// What happened to an instruction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum InstructionState {
    /// Understood; its first chunk is being made.
    Accepted = 0,
    /// Not understood (or not encodable): not executed, the robot keeps doing what it did.
    Rejected = 1,
    /// Its first chunk is published: the robot executes it from `took_effect_robot_ns`.
    InEffect = 2,
}

impl InstructionState {
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::Accepted,
            1 => Self::Rejected,
            2 => Self::InEffect,
            _ => return None,
        })
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Accepted => "accepted",
            Self::Rejected => "rejected",
            Self::InEffect => "in effect",
        }
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/InstructionStatus/v1")]
pub struct InstructionStatus {
    pub header: Header,
    pub instruction_id: u64,
    /// [`InstructionState`].
    pub state: u32,
    /// How closely the text matches what the model knows (cosine similarity to its nearest
    /// training phrasing); NaN when the model has no understanding check.
    pub confidence: f32,
    /// The confidence below which an instruction is rejected; NaN without a check.
    pub threshold: f32,
    pub reserved: u32,
    /// In effect: the robot time of the first frame executed with it, ns.
    pub took_effect_robot_ns: u64,
    /// Time from the instruction reaching Flow to this status, ns.
    pub after_ns: u64,
    /// The behaviour it was understood as ("" when unknown).
    pub behaviour: [u8; 32],
    /// The instruction's text (cut at 256 bytes, for display).
    pub text: [u8; 256],
    /// Why it was rejected, or what it replaced.
    pub reason: [u8; 160],
}
impl_message!(
    InstructionStatus,
    "daji/InstructionStatus/v1",
    kind = 9,
    version = 1,
    queue = 16,
    history = 1
);

impl InstructionStatus {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        instruction_id: u64,
        text: &str,
        state: InstructionState,
        behaviour: &str,
        confidence: Option<f32>,
        threshold: Option<f32>,
        reason: &str,
        stamp_ns: u64,
    ) -> Self {
        use crate::Message;
        let mut s = Self::zeroed();
        s.header = Header::new::<Self>(0, stamp_ns);
        s.instruction_id = instruction_id;
        s.state = state as u32;
        s.confidence = confidence.unwrap_or(f32::NAN);
        s.threshold = threshold.unwrap_or(f32::NAN);
        write_fixed_str(&mut s.behaviour, behaviour);
        write_fixed_str(&mut s.text, text);
        write_fixed_str(&mut s.reason, reason);
        s
    }

    pub fn state(&self) -> Option<InstructionState> {
        InstructionState::from_u32(self.state)
    }

    pub fn text(&self) -> String {
        read_fixed_str(&self.text)
    }

    pub fn behaviour(&self) -> String {
        read_fixed_str(&self.behaviour)
    }

    pub fn reason(&self) -> String {
        read_fixed_str(&self.reason)
    }

    /// The status as JSON: what `/daji/instruction_status` carries on ROS 2 and in bags.
    pub fn to_json(&self) -> serde_json::Value {
        let num = |v: f32| {
            if v.is_finite() {
                serde_json::json!(v)
            } else {
                serde_json::Value::Null
            }
        };
        let mut j = serde_json::json!({
            "id": self.instruction_id,
            "text": self.text(),
            "status": self.state().map_or("unknown", |s| s.as_str()),
            "behaviour": self.behaviour(),
            "confidence": num(self.confidence),
            "threshold": num(self.threshold),
            "reason": self.reason(),
            "after_ms": self.after_ns as f64 / 1e6,
            "stamp_ns": self.header.stamp_ns,
        });
        if self.state() == Some(InstructionState::InEffect) {
            j["robot_time_s"] = serde_json::json!(self.took_effect_robot_ns as f64 / 1e9);
        }
        j
    }

    /// ROS 2 mapping: JSON in a `std_msgs/String` (documented in docs/ros2.md).
    pub fn to_ros(&self) -> StringMsg {
        StringMsg {
            data: self.to_json().to_string(),
        }
    }

    /// One line for people (`daji say`).
    pub fn describe(&self) -> String {
        let conf = if self.confidence.is_finite() {
            format!(
                " (confidence {:.2}, threshold {:.2})",
                self.confidence, self.threshold
            )
        } else {
            String::new()
        };
        match self.state() {
            Some(InstructionState::Accepted) => format!(
                "understood as {}{conf}",
                match self.behaviour() {
                    b if b.is_empty() => "an instruction".to_string(),
                    b => b,
                }
            ),
            Some(InstructionState::Rejected) => format!("NOT understood{conf}: {}", self.reason()),
            Some(InstructionState::InEffect) => format!(
                "in effect from robot time {:.2} s, {:.0} ms after it reached DAJI-Flow",
                self.took_effect_robot_ns as f64 / 1e9,
                self.after_ns as f64 / 1e6
            ),
            None => "unknown status".into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_names_what_happened() {
        let s = InstructionStatus::new(
            7,
            "make me a sandwich",
            InstructionState::Rejected,
            "clap",
            Some(0.21),
            Some(0.45),
            "not understood",
            5,
        );
        let j = s.to_json();
        assert_eq!(j["status"], "rejected");
        assert_eq!(j["id"], 7);
        assert_eq!(j["text"], "make me a sandwich");
        assert!((j["confidence"].as_f64().unwrap() - 0.21).abs() < 1e-6);
        assert!(s.describe().starts_with("NOT understood"));
        let none =
            InstructionStatus::new(1, "x", InstructionState::Accepted, "", None, None, "", 0);
        assert!(none.to_json()["confidence"].is_null());
    }
}
