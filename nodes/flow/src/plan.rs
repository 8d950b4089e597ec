//! Which chunk DAJI-Flow makes when, on the robot clock: the chunk schedule, the chunks
//! published that have not started, and how a new instruction takes over. The `flow` node and
//! the in-process evaluation share it, so both switch the same way.

use std::collections::VecDeque;

use daji_control::intent::{ChunkDue, ChunkSchedule};
use serde::Deserialize;

/// How a new instruction takes over from the current one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Switch {
    /// At the earliest frame Flow can still reach (now + its generation latency + a margin):
    /// one chunk from that frame, conditioned on what ran and what was planned up to it, and
    /// the timeline continues from its end.
    #[default]
    Immediate,
    /// At the next chunk boundary: the chunks not started yet are regenerated.
    Boundary,
}

impl Switch {
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "immediate" => Ok(Self::Immediate),
            "boundary" => Ok(Self::Boundary),
            _ => Err(format!("expected immediate or boundary, found {s:?}")),
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Self::Immediate => "immediate",
            Self::Boundary => "boundary",
        }
    }
}

/// The chunk plan of one generator.
#[derive(Debug, Clone)]
pub struct ChunkPlan {
    schedule: ChunkSchedule,
    dt_ns: u64,
    switch: Switch,
    /// Published chunks whose first frame has not been reported yet.
    unstarted: Vec<ChunkDue>,
    /// Chunks to (re)make before the schedule's next one: a boundary switch's, or one whose
    /// generation was interrupted.
    redo: VecDeque<ChunkDue>,
    /// Where the frames of the chunks made so far end (robot time).
    made_until: Option<u64>,
}

impl ChunkPlan {
    pub fn new(dt_ns: u64, lead_chunks: u64, switch: Switch) -> Self {
        Self {
            schedule: ChunkSchedule::new(dt_ns, lead_chunks),
            dt_ns,
            switch,
            unstarted: Vec::new(),
            redo: VecDeque::new(),
            made_until: None,
        }
    }

    pub fn switch_mode(&self) -> Switch {
        self.switch
    }

    /// A robot time Act reported. True when the clock went back: the timeline starts over and
    /// the caller forgets the history it kept.
    pub fn observe(&mut self, t_ns: u64) -> bool {
        let back = self.schedule.observe(t_ns);
        if back {
            self.unstarted.clear();
            self.redo.clear();
            self.made_until = None;
        }
        back
    }

    /// The latest reported robot time.
    pub fn now(&self) -> Option<u64> {
        self.schedule.now()
    }

    /// A new episode.
    pub fn reset(&mut self) {
        self.schedule.reset();
        self.unstarted.clear();
        self.redo.clear();
        self.made_until = None;
    }

    /// A new instruction at robot time `t_ns`, whose first chunk can reach Act by robot time
    /// `reach_ns` (ignored at a boundary switch). Returns the robot time from which the plan is
    /// remade (the caller drops its planned frames from there), or None when no chunk is
    /// waiting to be replaced (the next one carries the new instruction anyway).
    pub fn switch(&mut self, t_ns: u64, reach_ns: u64) -> Option<u64> {
        self.unstarted.retain(|d| d.first_frame_ns > t_ns);
        let published_until = self.made_until?;
        match self.switch {
            Switch::Boundary => {
                let first = self.unstarted.first()?.first_frame_ns;
                self.redo = self.unstarted.iter().copied().collect();
                Some(first)
            }
            Switch::Immediate => {
                // On the tick grid of the reported clock, at least one tick ahead, and no later
                // than the frames made reach (Act never runs out of latents; a lockstep Act
                // waits there for the new chunk). Frames made up to `t` at most: Act waits at
                // (lockstep) or is past the end of the plan, and the new chunk starts there.
                // Within a chunk of now, so that the chunk is due at once (a flood of switches
                // never pushes the hand-over ahead of the generator).
                let reach_ns = reach_ns.min(t_ns + self.schedule.chunk_ns());
                let ticks = reach_ns.saturating_sub(t_ns).div_ceil(self.dt_ns).max(1);
                let first = if published_until > t_ns {
                    (t_ns + ticks * self.dt_ns).min(published_until)
                } else {
                    t_ns
                };
                self.unstarted.clear();
                self.redo.clear();
                self.schedule.restart_at(first);
                Some(first)
            }
        }
    }

    /// The next chunk to make at robot time `t_ns`, if one is due (call until None).
    pub fn due(&mut self, t_ns: u64) -> Option<ChunkDue> {
        self.unstarted.retain(|d| d.first_frame_ns > t_ns);
        let due = match self.redo.pop_front() {
            Some(d) => d,
            None => self.schedule.due(t_ns)?,
        };
        if due.first_frame_ns > t_ns && !self.unstarted.contains(&due) {
            self.unstarted.push(due);
        }
        Some(due)
    }

    /// A chunk from [`Self::due`] was made and sent.
    pub fn made(&mut self, due: ChunkDue) {
        let end = due.first_frame_ns + self.schedule.chunk_ns();
        self.made_until = Some(self.made_until.map_or(end, |u| u.max(end)));
    }

    /// A chunk from [`Self::due`] that was not made (its generation gave way to a new
    /// instruction): it is due again unless a switch replaces it.
    pub fn not_made(&mut self, due: ChunkDue) {
        self.unstarted.retain(|d| *d != due);
        self.redo.push_front(due);
    }
}

/// The robot time one chunk takes to make, from the recent ones: the second slowest of the
/// last [`Self::WINDOW`] (one outlier, such as the first chunk's warm-up, does not count) plus
/// a margin (a best-effort generator is preempted at times).
#[derive(Debug, Clone)]
pub struct GenerationLatency {
    recent: VecDeque<u64>,
    margin_ns: u64,
}

impl GenerationLatency {
    pub const WINDOW: usize = 16;
    /// Assumed before the first chunk was timed.
    const FIRST_GUESS_NS: u64 = 150_000_000;

    pub fn new(margin_ns: u64) -> Self {
        Self {
            recent: VecDeque::with_capacity(Self::WINDOW),
            margin_ns,
        }
    }

    pub fn record(&mut self, ns: u64) {
        if self.recent.len() == Self::WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back(ns);
    }

    /// Time from now until a chunk started now is at Act.
    pub fn estimate_ns(&self) -> u64 {
        let mut v: Vec<u64> = self.recent.iter().copied().collect();
        v.sort_unstable();
        let slow = match v.len() {
            0 => Self::FIRST_GUESS_NS,
            1 => v[0],
            n => v[n - 2],
        };
        slow + self.margin_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: u64 = 20_000_000;
    const CHUNK: u64 = 15 * DT;

    fn all_due(p: &mut ChunkPlan, t: u64) -> Vec<u64> {
        let mut made = Vec::new();
        while let Some(d) = p.due(t) {
            p.made(d);
            made.push(d.first_frame_ns);
        }
        made
    }

    #[test]
    fn boundary_switch_remakes_the_chunks_not_started() {
        let mut p = ChunkPlan::new(DT, 1, Switch::Boundary);
        let t0 = 10 * DT;
        p.observe(t0);
        assert_eq!(all_due(&mut p, t0), [t0, t0 + CHUNK]);
        let t = t0 + 4 * DT;
        p.observe(t);
        assert_eq!(p.switch(t, t + 5 * DT), Some(t0 + CHUNK));
        assert_eq!(all_due(&mut p, t), [t0 + CHUNK]);
        // The schedule goes on after the boundary.
        p.observe(t0 + CHUNK);
        assert_eq!(all_due(&mut p, t0 + CHUNK), [t0 + 2 * CHUNK]);
    }

    #[test]
    fn immediate_switch_restarts_the_timeline_at_the_reachable_tick() {
        let mut p = ChunkPlan::new(DT, 1, Switch::Immediate);
        let t0 = 10 * DT;
        p.observe(t0);
        assert_eq!(all_due(&mut p, t0), [t0, t0 + CHUNK]);
        let t = t0 + 4 * DT;
        p.observe(t);
        // 90 ms of latency: the hand-over is 5 ticks ahead (rounded up to the tick grid).
        let at = p.switch(t, t + 90_000_000).unwrap();
        assert_eq!(at, t + 5 * DT);
        assert_eq!(all_due(&mut p, t), [at]);
        // The chunk after it is due when it starts, and the timeline stays contiguous.
        p.observe(at - DT);
        assert_eq!(all_due(&mut p, at - DT), Vec::<u64>::new());
        p.observe(at);
        assert_eq!(all_due(&mut p, at), [at + CHUNK]);
        // Never past the published frames, nor more than a chunk ahead (due at once).
        let late = p.switch(at, at + 5 * CHUNK).unwrap();
        assert_eq!(late, at + CHUNK);
        assert_eq!(all_due(&mut p, at), [at + CHUNK]);
        // Nothing scheduled yet: the first chunk carries the instruction.
        let mut fresh = ChunkPlan::new(DT, 1, Switch::Immediate);
        assert_eq!(fresh.switch(t, t + DT), None);
    }

    #[test]
    fn an_interrupted_chunk_is_due_again_unless_a_switch_replaces_it() {
        let mut p = ChunkPlan::new(DT, 1, Switch::Immediate);
        p.observe(0);
        let first = p.due(0).unwrap();
        p.made(first);
        let second = p.due(0).unwrap();
        p.not_made(second);
        assert_eq!(p.due(0), Some(second));
        p.not_made(second);
        let at = p.switch(3 * DT, 6 * DT).unwrap();
        assert_eq!(all_due(&mut p, 3 * DT), [at]);
        assert!(at > first.first_frame_ns && at < second.first_frame_ns);
        // The hand-over never lands past the frames made: the second chunk was not.
        let mut p = ChunkPlan::new(DT, 1, Switch::Immediate);
        p.observe(0);
        let first = p.due(0).unwrap();
        p.made(first);
        let second = p.due(0).unwrap();
        p.not_made(second);
        let t = 13 * DT;
        p.observe(t);
        assert_eq!(p.switch(t, t + 5 * DT), Some(CHUNK));
        // A lockstep Act that waits at the end of the frames made: the new chunk starts there.
        let d = p.due(t).unwrap();
        p.made(d);
        p.observe(2 * CHUNK);
        assert_eq!(p.switch(2 * CHUNK, 2 * CHUNK + 5 * DT), Some(2 * CHUNK));
    }

    #[test]
    fn latency_is_the_second_slowest_recent_chunk_plus_the_margin() {
        let mut l = GenerationLatency::new(DT);
        assert_eq!(l.estimate_ns(), 150_000_000 + DT);
        l.record(60_000_000);
        assert_eq!(l.estimate_ns(), 60_000_000 + DT);
        l.record(400_000_000);
        l.record(80_000_000);
        assert_eq!(l.estimate_ns(), 80_000_000 + DT);
        for _ in 0..GenerationLatency::WINDOW {
            l.record(50_000_000);
        }
        assert_eq!(l.estimate_ns(), 50_000_000 + DT);
    }
}
