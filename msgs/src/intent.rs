//! Intent latents: what DAJI-Flow generates and DAJI-Act executes.

use crate::ros::{ExecutedIntentMsg, IntentChunkMsg, RosConversionError, StdHeader, Time};
use crate::{impl_message, Header, Message, ZeroCopySend};

/// Latents per chunk: H = 15 frames, 0.3 s at 50 Hz.
pub const CHUNK_LEN: usize = 15;
/// Size of one intent latent z_t (d_z).
pub const LATENT_DIM: usize = 64;

/// The next H latents DAJI-Flow generated, to be applied one per control tick from
/// `first_frame_ns` on.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/IntentChunk/v1")]
pub struct IntentChunk {
    pub header: Header,
    /// 0, 1, 2 ... for successive chunks of one generator run.
    pub chunk_index: u64,
    /// Robot time (`RobotState::robot_time_ns`, the clock Act reports in
    /// [`ExecutedIntent::robot_time_ns`]) at which its first latent is due.
    pub first_frame_ns: u64,
    /// The [`crate::Instruction`] it was generated for.
    pub instruction_id: u64,
    pub latents: [[f32; LATENT_DIM]; CHUNK_LEN],
}
impl_message!(
    IntentChunk,
    "daji/IntentChunk/v1",
    kind = 3,
    version = 1,
    queue = 8,
    history = 1
);

impl IntentChunk {
    pub fn is_finite(&self) -> bool {
        self.latents.iter().flatten().all(|v| v.is_finite())
    }

    /// ROS 2 mapping: `daji_msgs/IntentChunk` (see [`IntentChunkMsg`]).
    pub fn to_ros(&self) -> IntentChunkMsg {
        IntentChunkMsg {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: String::new(),
            },
            format: self.header.format,
            seq: self.header.seq,
            chunk_index: self.chunk_index,
            first_frame_time: Time::from_ns(self.first_frame_ns),
            instruction_id: self.instruction_id,
            chunk_len: CHUNK_LEN as u32,
            latent_dim: LATENT_DIM as u32,
            latents: self.latents.iter().flatten().copied().collect(),
        }
    }

    /// Inverse of [`Self::to_ros`]; refuses another layout version or shape.
    pub fn from_ros(m: &IntentChunkMsg) -> Result<Self, RosConversionError> {
        let header = Header {
            format: m.format,
            reserved: 0,
            seq: m.seq,
            stamp_ns: m.header.stamp.to_ns(),
        };
        header
            .check::<Self>()
            .map_err(|e| RosConversionError(format!("daji_msgs/IntentChunk: {e}")))?;
        if m.chunk_len as usize != CHUNK_LEN
            || m.latent_dim as usize != LATENT_DIM
            || m.latents.len() != CHUNK_LEN * LATENT_DIM
        {
            return Err(RosConversionError(format!(
                "daji_msgs/IntentChunk: shape {}x{} with {} values, this build expects {CHUNK_LEN}x{LATENT_DIM}",
                m.chunk_len,
                m.latent_dim,
                m.latents.len()
            )));
        }
        let mut c = Self::zeroed();
        c.header = header;
        c.chunk_index = m.chunk_index;
        c.first_frame_ns = m.first_frame_time.to_ns();
        c.instruction_id = m.instruction_id;
        for (row, src) in c.latents.iter_mut().zip(m.latents.chunks_exact(LATENT_DIM)) {
            row.copy_from_slice(src);
        }
        Ok(c)
    }
}

/// The latent DAJI-Act really applied at one control tick; DAJI-Flow builds its history from
/// these, so the history reflects what the robot did, not what was planned.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/ExecutedIntent/v2")]
pub struct ExecutedIntent {
    pub header: Header,
    /// The tick of the state it answered (`RobotState::tick`).
    pub tick: u64,
    /// That state's robot time: the clock intent chunks are scheduled on.
    pub robot_time_ns: u64,
    /// The chunk the latent came from.
    pub chunk_index: u64,
    pub instruction_id: u64,
    /// Index inside that chunk (0..CHUNK_LEN).
    pub frame: u32,
    /// 0 = frame `frame` of chunk `chunk_index`; 1 = the last latent, held because nothing
    /// was due (grace period); 2 = no latent (standing, damping or e-stop); 3 = (lockstep)
    /// waiting for a chunk that covers this tick; 4 = nothing due past the grace period: the
    /// model's learned stop latent.
    pub source: u32,
    pub latent: [f32; LATENT_DIM],
}
impl_message!(
    ExecutedIntent,
    "daji/ExecutedIntent/v2",
    kind = 4,
    version = 2,
    queue = 64,
    history = 0
);

impl ExecutedIntent {
    /// ROS 2 mapping: `daji_msgs/ExecutedIntent` (see [`ExecutedIntentMsg`]).
    pub fn to_ros(&self) -> ExecutedIntentMsg {
        ExecutedIntentMsg {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: String::new(),
            },
            format: self.header.format,
            seq: self.header.seq,
            tick: self.tick,
            robot_time: Time::from_ns(self.robot_time_ns),
            chunk_index: self.chunk_index,
            frame: self.frame,
            source: self.source as u8,
            instruction_id: self.instruction_id,
            latent: self.latent.to_vec(),
        }
    }

    /// Inverse of [`Self::to_ros`]; refuses another layout version or latent size.
    pub fn from_ros(m: &ExecutedIntentMsg) -> Result<Self, RosConversionError> {
        let header = Header {
            format: m.format,
            reserved: 0,
            seq: m.seq,
            stamp_ns: m.header.stamp.to_ns(),
        };
        header
            .check::<Self>()
            .map_err(|e| RosConversionError(format!("daji_msgs/ExecutedIntent: {e}")))?;
        if m.latent.len() != LATENT_DIM {
            return Err(RosConversionError(format!(
                "daji_msgs/ExecutedIntent: latent has {} values, this build expects {LATENT_DIM}",
                m.latent.len()
            )));
        }
        let mut e = Self::zeroed();
        e.header = header;
        e.tick = m.tick;
        e.robot_time_ns = m.robot_time.to_ns();
        e.chunk_index = m.chunk_index;
        e.frame = m.frame;
        e.source = m.source as u32;
        e.instruction_id = m.instruction_id;
        e.latent.copy_from_slice(&m.latent);
        Ok(e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunk_roundtrips_through_ros() {
        let mut c = IntentChunk::zeroed();
        c.header = Header::new::<IntentChunk>(42, 1_700_000_000_123_456_789);
        c.chunk_index = 7;
        c.first_frame_ns = 1_700_000_000_200_000_000;
        c.instruction_id = 9;
        for (i, v) in c.latents.iter_mut().flatten().enumerate() {
            *v = i as f32 * 0.001;
        }
        let m = c.to_ros();
        assert_eq!(m.latents.len(), 960);
        assert_eq!(m.latents[64], c.latents[1][0]);
        assert_eq!(IntentChunk::from_ros(&m).unwrap(), c);
    }

    #[test]
    fn chunk_from_ros_refuses_other_version_and_shape() {
        let mut m = IntentChunk::zeroed().to_ros();
        m.format = crate::format(3, 2);
        let e = IntentChunk::from_ros(&m).unwrap_err();
        assert!(e.0.contains("version 2"), "{e}");
        let mut m = IntentChunk::zeroed().to_ros();
        m.latents.pop();
        assert!(IntentChunk::from_ros(&m)
            .unwrap_err()
            .0
            .contains("959 values"));
    }

    #[test]
    fn executed_intent_roundtrips_through_ros() {
        let mut e = ExecutedIntent::zeroed();
        e.tick = 100;
        e.robot_time_ns = 2_000_000_000;
        e.frame = 14;
        e.source = 1;
        e.latent[63] = -2.5;
        assert_eq!(ExecutedIntent::from_ros(&e.to_ros()).unwrap(), e);
    }
}
