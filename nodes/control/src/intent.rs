//! The intent timeline shared by DAJI-Flow (producer) and DAJI-Act (consumer).
//!
//! Time is the robot's clock (`RobotState::robot_time_ns`): a chunk's latent k is due at
//! `first_frame_ns + k·dt`. Act reports every tick as an `ExecutedIntent` carrying that
//! clock, so a producer on another host needs nothing else to stay aligned:
//! [`ChunkSchedule`] turns the executed stream into "produce chunk n for time t" decisions,
//! keeping `lead` chunks ahead, and [`IntentBuffer`] picks the latent for a tick.

use daji_msgs::{IntentChunk, CHUNK_LEN, LATENT_DIM};

/// Where the latent of a tick came from (`ExecutedIntent::source`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum IntentSource {
    /// Frame `frame` of chunk `chunk_index`.
    Chunk = 0,
    /// Nothing due: the last latent, held for at most the grace period.
    Held = 1,
    /// No latent: the safety layer stood, damped or stopped the robot.
    None = 2,
    /// (lockstep) Act waits for a chunk covering this tick before answering it.
    Waiting = 3,
    /// Nothing due past the grace period: the model's learned stop latent (a stand from any
    /// motion).
    Stop = 4,
}

impl IntentSource {
    pub fn from_u32(v: u32) -> Option<Self> {
        [
            Self::Chunk,
            Self::Held,
            Self::None,
            Self::Waiting,
            Self::Stop,
        ]
        .into_iter()
        .find(|s| *s as u32 == v)
    }
}

/// A latent picked for a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latent<'a> {
    pub chunk_index: u64,
    pub instruction_id: u64,
    pub frame: u32,
    pub z: &'a [f32; LATENT_DIM],
}

/// The newest few chunks, searched by time. Chunks with a non-finite value never enter.
#[derive(Debug, Clone)]
pub struct IntentBuffer {
    dt_ns: u64,
    /// Oldest first; a newer arrival wins where chunks overlap.
    chunks: Vec<IntentChunk>,
    capacity: usize,
}

impl IntentBuffer {
    pub fn new(dt_ns: u64) -> Self {
        Self {
            dt_ns,
            chunks: Vec::with_capacity(8),
            capacity: 8,
        }
    }

    pub fn clear(&mut self) {
        self.chunks.clear();
    }

    pub fn dt_ns(&self) -> u64 {
        self.dt_ns
    }

    /// Adds a chunk; refuses (and explains) one with NaN/Inf.
    pub fn push(&mut self, c: &IntentChunk) -> Result<(), String> {
        if let Some(i) = c.latents.iter().flatten().position(|v| !v.is_finite()) {
            return Err(format!(
                "intent chunk {} (instruction {}) rejected: latent {} value {} is {}",
                c.chunk_index,
                c.instruction_id,
                i / LATENT_DIM,
                i % LATENT_DIM,
                c.latents[i / LATENT_DIM][i % LATENT_DIM]
            ));
        }
        if self.chunks.len() == self.capacity {
            self.chunks.remove(0);
        }
        self.chunks.push(*c);
        Ok(())
    }

    /// Frame of `c` due at `t_ns` (to the nearest tick), if inside the chunk.
    fn frame_of(&self, c: &IntentChunk, t_ns: u64) -> Option<u32> {
        let rel = (t_ns + self.dt_ns / 2).checked_sub(c.first_frame_ns)?;
        let k = rel / self.dt_ns;
        (k < CHUNK_LEN as u64).then_some(k as u32)
    }

    /// The latent due at `t_ns`: the newest-arrived chunk covering it.
    pub fn at(&self, t_ns: u64) -> Option<Latent<'_>> {
        self.chunks.iter().rev().find_map(|c| {
            self.frame_of(c, t_ns).map(|k| Latent {
                chunk_index: c.chunk_index,
                instruction_id: c.instruction_id,
                frame: k,
                z: &c.latents[k as usize],
            })
        })
    }

    /// Drops chunks that end before `t_ns`.
    pub fn forget_before(&mut self, t_ns: u64) {
        let dt = self.dt_ns;
        self.chunks
            .retain(|c| c.first_frame_ns + CHUNK_LEN as u64 * dt + dt / 2 > t_ns);
    }
}

/// A chunk a producer should make now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkDue {
    pub chunk_index: u64,
    pub first_frame_ns: u64,
}

/// Producer side: which chunk is due next, from the robot clock seen in `ExecutedIntent`s.
#[derive(Debug, Clone)]
pub struct ChunkSchedule {
    dt_ns: u64,
    lead: u64,
    next: Option<ChunkDue>,
    last_t: Option<u64>,
}

impl ChunkSchedule {
    /// `lead`: chunks to keep published beyond the one executing (≥ 1 so generation of
    /// chunk n + 1 overlaps the execution of chunk n).
    pub fn new(dt_ns: u64, lead: u64) -> Self {
        Self {
            dt_ns,
            lead: lead.max(1),
            next: None,
            last_t: None,
        }
    }

    pub fn chunk_ns(&self) -> u64 {
        CHUNK_LEN as u64 * self.dt_ns
    }

    /// Act reported robot time `t_ns`. Returns the chunk to produce now, if one is due (call
    /// again until None). The first chunk starts at the first reported tick.
    pub fn due(&mut self, t_ns: u64) -> Option<ChunkDue> {
        let next = *self.next.get_or_insert(ChunkDue {
            chunk_index: 0,
            first_frame_ns: t_ns,
        });
        // A robot clock that jumped past what was planned (restart, long stall): restart the
        // timeline at the current tick instead of producing a backlog of stale chunks.
        if next.first_frame_ns + self.chunk_ns() + self.dt_ns / 2 <= t_ns {
            self.next = Some(ChunkDue {
                chunk_index: next.chunk_index,
                first_frame_ns: t_ns,
            });
            return self.due(t_ns);
        }
        if next.first_frame_ns <= t_ns + self.lead * self.chunk_ns() {
            self.next = Some(ChunkDue {
                chunk_index: next.chunk_index + 1,
                first_frame_ns: next.first_frame_ns + self.chunk_ns(),
            });
            Some(next)
        } else {
            None
        }
    }

    /// Continues the timeline with the next chunk at `first_frame_ns` (an instruction switch
    /// that takes over mid-chunk); chunk indices keep counting.
    pub fn restart_at(&mut self, first_frame_ns: u64) {
        let chunk_index = self.next.map_or(0, |n| n.chunk_index);
        self.next = Some(ChunkDue {
            chunk_index,
            first_frame_ns,
        });
    }

    /// The chunk after the last one handed out (its first frame is where the published
    /// timeline ends); None before the first.
    pub fn next(&self) -> Option<ChunkDue> {
        self.next
    }

    /// Records a reported robot time. True when the clock went back (a reset robot): the
    /// timeline then starts over, and the caller drops what it planned on the old one.
    pub fn observe(&mut self, t_ns: u64) -> bool {
        let back = self.last_t.is_some_and(|l| t_ns < l);
        self.last_t = Some(t_ns);
        if back {
            self.next = None;
        }
        back
    }

    /// The latest reported robot time.
    pub fn now(&self) -> Option<u64> {
        self.last_t
    }

    /// Start over (a new episode).
    pub fn reset(&mut self) {
        self.next = None;
        self.last_t = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use daji_msgs::Message;

    const DT: u64 = 20_000_000;

    fn chunk(index: u64, first: u64, value: f32) -> IntentChunk {
        let mut c = IntentChunk::zeroed();
        c.chunk_index = index;
        c.first_frame_ns = first;
        for (k, row) in c.latents.iter_mut().enumerate() {
            row[0] = value + k as f32;
        }
        c
    }

    #[test]
    fn latents_are_picked_by_time_and_newer_chunks_win() {
        let mut b = IntentBuffer::new(DT);
        assert!(b.at(0).is_none());
        b.push(&chunk(0, 1_000 * DT, 0.0)).unwrap();
        assert!(b.at(999 * DT).is_none(), "before the chunk");
        let l = b.at(1_003 * DT + DT / 3).unwrap();
        assert_eq!((l.chunk_index, l.frame, l.z[0]), (0, 3, 3.0));
        assert_eq!(b.at(1_014 * DT).unwrap().frame, 14);
        assert!(b.at(1_015 * DT).is_none(), "after the last frame");
        // An overlapping newer chunk takes over from its first frame.
        b.push(&chunk(1, 1_010 * DT, 100.0)).unwrap();
        assert_eq!(b.at(1_009 * DT).unwrap().chunk_index, 0);
        let l = b.at(1_012 * DT).unwrap();
        assert_eq!((l.chunk_index, l.z[0]), (1, 102.0));
        b.forget_before(1_020 * DT);
        assert!(b.at(1_012 * DT).unwrap().chunk_index == 1);
        b.forget_before(1_030 * DT);
        assert!(b.at(1_024 * DT).is_none());
    }

    #[test]
    fn non_finite_chunks_are_refused_with_the_position() {
        let mut b = IntentBuffer::new(DT);
        let mut c = chunk(4, 0, 0.0);
        c.latents[7][3] = f32::NAN;
        let e = b.push(&c).unwrap_err();
        assert!(
            e.contains("chunk 4") && e.contains("latent 7 value 3"),
            "{e}"
        );
        c.latents[7][3] = f32::INFINITY;
        assert!(b.push(&c).is_err());
        assert!(b.at(0).is_none());
    }

    #[test]
    fn schedule_keeps_one_chunk_ahead_and_restarts_after_a_jump() {
        let mut s = ChunkSchedule::new(DT, 1);
        let t0 = 5 * DT;
        // First report: chunk 0 at t0 and chunk 1 right after it (lead 1).
        assert_eq!(
            s.due(t0),
            Some(ChunkDue {
                chunk_index: 0,
                first_frame_ns: t0
            })
        );
        assert_eq!(s.due(t0).unwrap().first_frame_ns, t0 + 15 * DT);
        assert_eq!(s.due(t0), None);
        // Chunk 2 becomes due when chunk 1 starts executing.
        assert_eq!(s.due(t0 + 14 * DT), None);
        assert_eq!(s.due(t0 + 15 * DT).unwrap().chunk_index, 2);
        // The clock goes back (reset robot): a new timeline from the next report.
        assert!(!s.observe(t0 + 20 * DT));
        assert!(s.observe(3 * DT));
        assert_eq!(s.due(3 * DT).unwrap().first_frame_ns, 3 * DT);
        let mut s = ChunkSchedule::new(DT, 1);
        for t in [t0, t0, t0 + 15 * DT] {
            s.due(t);
        }
        // The clock jumps far ahead: restart at the current tick.
        let late = t0 + 500 * DT;
        assert_eq!(
            s.due(late),
            Some(ChunkDue {
                chunk_index: 3,
                first_frame_ns: late
            })
        );
    }
}
