//! The subscribed iceoryx2 topics: each drains its queue into CDR messages for the bag.

use daji_msgs::ros::{DiagnosticArray, StdHeader, Time};
use daji_msgs::{
    EStop, ExecutedIntent, Instruction, InstructionStatus, IntentChunk, JointCommand, Message,
    NodeStatus, RobotState, VelocityCommand,
};
use daji_runtime::transport::{topics, Inbox, Subscriber, Transport, TransportError};

use crate::bag::{self};

/// One subscribed topic: drains its queue into CDR messages.
pub(crate) trait Source {
    fn inbox(&self) -> &dyn Inbox;
    /// Calls `out(channel, seq key, seq, publish_ns, cdr)` for every queued message.
    fn drain(&self, out: &mut dyn FnMut(&dyn Recordable));
}

/// A daji message as it goes into the bag.
pub trait Recordable {
    fn header(&self) -> &daji_msgs::Header;
    /// Distinguishes publishers whose sequence numbers are independent (node name for status).
    fn seq_key(&self) -> String {
        String::new()
    }
    fn cdr(&self) -> Vec<u8>;
    fn as_state(&self) -> Option<&RobotState> {
        None
    }
}

macro_rules! recordable {
    ($t:ty, |$m:ident| $cdr:expr) => {
        impl Recordable for $t {
            fn header(&self) -> &daji_msgs::Header {
                &self.header
            }
            fn cdr(&self) -> Vec<u8> {
                let $m = self;
                bag::to_cdr(&$cdr)
            }
        }
    };
}
recordable!(JointCommand, |m| m.to_ros());
recordable!(IntentChunk, |m| m.to_ros());
recordable!(ExecutedIntent, |m| m.to_ros());
recordable!(Instruction, |m| m.to_daji_ros());
recordable!(VelocityCommand, |m| m.to_daji_ros());
recordable!(EStop, |m| m.to_ros());
recordable!(InstructionStatus, |m| m.to_ros());

impl Recordable for RobotState {
    fn header(&self) -> &daji_msgs::Header {
        &self.header
    }
    fn cdr(&self) -> Vec<u8> {
        bag::to_cdr(&self.to_ros())
    }
    fn as_state(&self) -> Option<&RobotState> {
        Some(self)
    }
}

impl Recordable for NodeStatus {
    fn header(&self) -> &daji_msgs::Header {
        &self.header
    }
    /// One sequence per publisher: a process's status publisher (its kind tells the recorder's
    /// per-topic publisher apart from its own telemetry).
    fn seq_key(&self) -> String {
        format!("{}:{}", self.pid, self.kind())
    }
    fn cdr(&self) -> Vec<u8> {
        bag::to_cdr(&DiagnosticArray {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: String::new(),
            },
            status: vec![self.to_ros()],
        })
    }
}

struct Typed<T: Message>(Subscriber<T>);

impl<T: Message + Recordable> Source for Typed<T> {
    fn inbox(&self) -> &dyn Inbox {
        &self.0
    }
    fn drain(&self, out: &mut dyn FnMut(&dyn Recordable)) {
        loop {
            match self.0.receive() {
                Ok(Some(m)) => out(&*m),
                Ok(None) => break,
                Err(e) => log::warn!("{}: {e}", self.0.topic()),
            }
        }
    }
}

pub(crate) fn source(t: &Transport, topic: &str) -> Result<Box<dyn Source>, TransportError> {
    Ok(match topic {
        topics::ROBOT_STATE => Box::new(Typed(t.observer::<RobotState>(topic)?)),
        topics::JOINT_COMMAND => Box::new(Typed(t.observer::<JointCommand>(topic)?)),
        topics::INTENT_CHUNK => Box::new(Typed(t.observer::<IntentChunk>(topic)?)),
        topics::EXECUTED_INTENT => Box::new(Typed(t.observer::<ExecutedIntent>(topic)?)),
        topics::INSTRUCTION => Box::new(Typed(t.observer::<Instruction>(topic)?)),
        topics::DIAGNOSTICS => Box::new(Typed(t.observer::<NodeStatus>(topic)?)),
        topics::VELOCITY_COMMAND => Box::new(Typed(t.observer::<VelocityCommand>(topic)?)),
        topics::ESTOP => Box::new(Typed(t.observer::<EStop>(topic)?)),
        topics::INSTRUCTION_STATUS => Box::new(Typed(t.observer::<InstructionStatus>(topic)?)),
        other => return Err(TransportError::InvalidTopic(other.to_string())),
    })
}

/// The subscribed topics (kept apart from [`Recorder`] so an event loop can hold their
/// inboxes while the recorder writes).
pub struct Sources(pub(crate) Vec<(usize, Box<dyn Source>)>);

impl Sources {
    pub fn inboxes(&self) -> Vec<&dyn Inbox> {
        self.0.iter().map(|(_, s)| s.inbox()).collect()
    }
}
