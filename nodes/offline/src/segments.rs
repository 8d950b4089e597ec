//! A streaming rollout scored instruction by instruction: whether each behaviour of the script
//! was done in its segment, and how smooth the hand-over into it was (the evaluation of
//! instruction switching).

use serde::Serialize;

use crate::scoring::{best_lag_similarity, did_behaviour, peak_mean};
use crate::teacher::Script;

/// Jerk is measured within this of a switch (s), as the paper's switch PJ/MJ.
pub const SWITCH_WINDOW_S: f64 = 0.5;

/// One segment of a behaviour script in a rollout.
#[derive(Debug, Clone, Serialize)]
pub struct SegmentResult {
    pub start_s: f64,
    pub behaviour: &'static str,
    /// The behaviour was done (no fall by the segment's end; the velocity after the settling
    /// time, and the gesture, as for a single-behaviour rollout).
    pub accurate: bool,
    pub achieved: Option<[f64; 3]>,
    pub hand_correlation: Option<f64>,
    /// Peak and mean jerk within ±[`SWITCH_WINDOW_S`] of the switch into it (None for the
    /// first segment).
    pub switch_peak_jerk: Option<f64>,
    pub switch_mean_jerk: Option<f64>,
}

/// Hand positions (both hands, pelvis frame) per tick.
pub type HandTrack<'a> = &'a [[f64; 6]];

/// What a rollout recorded per tick, for [`score`].
pub struct Trace<'a> {
    pub dt: f64,
    pub settle_s: f64,
    /// Tick of the fall, if any.
    pub fall_tick: Option<usize>,
    /// (vx, vy, yaw rate) in the heading frame after each tick.
    pub body_velocity: &'a [[f64; 3]],
    /// Joint jerk per tick (`jerks` of the positions).
    pub jerk: &'a [f64],
    /// Achieved and scripted hand positions per tick (scripts with a gesture).
    pub hands: Option<(HandTrack<'a>, HandTrack<'a>)>,
}

/// The segments of `script` (a script of one segment gives one, with no switch).
pub fn score(script: &Script, t: &Trace) -> Vec<SegmentResult> {
    let ticks = t.body_velocity.len();
    let tick_of = |s: f64| ((s / t.dt).round() as usize).min(ticks);
    let w = (SWITCH_WINDOW_S / t.dt) as usize;
    let starts: Vec<usize> = script.segments.iter().map(|(s, _)| tick_of(*s)).collect();
    script
        .segments
        .iter()
        .enumerate()
        .map(|(i, (start_s, b))| {
            let (s, e) = (starts[i], starts.get(i + 1).copied().unwrap_or(ticks));
            let settled = (s + (t.settle_s / t.dt).round() as usize).min(e);
            let v = &t.body_velocity[settled..e];
            let achieved = (!v.is_empty()).then(|| {
                std::array::from_fn(|k| v.iter().map(|x| x[k]).sum::<f64>() / v.len() as f64)
            });
            let hand_correlation = match (b.gesture, t.hands) {
                (Some(_), Some((got, want))) if e > s => {
                    let e = e.min(got.len()).min(want.len());
                    best_lag_similarity(&got[s..e], &want[s..e], (1.0 / t.dt) as usize)
                }
                _ => None,
            };
            let fell = t.fall_tick.is_some_and(|f| f < e);
            // Only switches whose whole window was recorded (none after a fall).
            let (switch_peak_jerk, switch_mean_jerk) = if i == 0 || s + w + 1 > t.jerk.len() {
                (None, None)
            } else {
                let (p, m) = peak_mean(&t.jerk[s.saturating_sub(w)..s + w + 1]);
                (Some(p), Some(m))
            };
            SegmentResult {
                start_s: *start_s,
                behaviour: b.name,
                accurate: did_behaviour(b, fell, achieved, hand_correlation),
                achieved,
                hand_correlation,
                switch_peak_jerk,
                switch_mean_jerk,
            }
        })
        .collect()
}

/// Switch smoothness over many rollouts: the mean of each switch's peak and mean jerk, over
/// every switch and over the switches into `stand` (a stop).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct SwitchJerk {
    pub switches: usize,
    pub peak: f64,
    pub mean: f64,
    pub stops: usize,
    pub stop_peak: f64,
    pub stop_mean: f64,
    /// Share of segments whose behaviour was done, %.
    pub accuracy_pct: f64,
}

pub fn switch_jerk<'a>(segments: impl IntoIterator<Item = &'a SegmentResult>) -> SwitchJerk {
    let mut j = SwitchJerk::default();
    let (mut done, mut n) = (0usize, 0usize);
    for s in segments {
        n += 1;
        done += s.accurate as usize;
        let (Some(p), Some(m)) = (s.switch_peak_jerk, s.switch_mean_jerk) else {
            continue;
        };
        j.switches += 1;
        j.peak += p;
        j.mean += m;
        if s.behaviour == "stand" {
            j.stops += 1;
            j.stop_peak += p;
            j.stop_mean += m;
        }
    }
    let avg = |x: f64, k: usize| if k > 0 { x / k as f64 } else { f64::NAN };
    SwitchJerk {
        peak: avg(j.peak, j.switches),
        mean: avg(j.mean, j.switches),
        stop_peak: avg(j.stop_peak, j.stops),
        stop_mean: avg(j.stop_mean, j.stops),
        accuracy_pct: avg(100.0 * done as f64, n),
        ..j
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::teacher::behaviour;

    #[test]
    fn segments_are_scored_on_their_own_ticks_and_switch_windows() {
        let script = Script {
            segments: vec![
                (0.0, behaviour("walk_forward").unwrap()),
                (1.0, behaviour("stand").unwrap()),
            ],
        };
        let dt = 0.02;
        // Walking at 0.5 m/s for the first second, then standing.
        let vel: Vec<[f64; 3]> = (0..100)
            .map(|k| if k < 50 { [0.5, 0.0, 0.0] } else { [0.0; 3] })
            .collect();
        let mut jerk = vec![0.001; 100];
        jerk[52] = 0.5;
        let t = Trace {
            dt,
            settle_s: 0.2,
            fall_tick: None,
            body_velocity: &vel,
            jerk: &jerk,
            hands: None,
        };
        let s = score(&script, &t);
        assert_eq!(s.len(), 2);
        assert!(s[0].accurate && s[1].accurate, "{s:?}");
        assert_eq!(s[0].switch_peak_jerk, None);
        assert_eq!(s[1].switch_peak_jerk, Some(0.5));
        let j = switch_jerk(&s);
        assert_eq!((j.switches, j.stops), (1, 1));
        assert_eq!((j.peak, j.stop_peak, j.accuracy_pct), (0.5, 0.5, 100.0));
        // A fall in the second segment fails it, not the first.
        let fell = score(
            &script,
            &Trace {
                fall_tick: Some(70),
                ..t
            },
        );
        assert!(fell[0].accurate && !fell[1].accurate);
        // A rollout that stopped at a fall has no jerk for the switches after it.
        let stopped = score(
            &script,
            &Trace {
                fall_tick: Some(40),
                jerk: &jerk[..40],
                ..t
            },
        );
        assert_eq!(stopped[1].switch_peak_jerk, None);
        assert_eq!(switch_jerk(&stopped).switches, 0);
    }
}
