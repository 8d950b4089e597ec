//! The figures a behaviour is scored by, shared by whole rollouts (`eval`) and the segments
//! of streaming ones (`segments`).

/// Walking accuracy: each nonzero command component within this fraction of its nominal
/// value, with the right sign.
pub const VELOCITY_TOLERANCE: f64 = 0.3;
/// Components the behaviour leaves at zero stay within this (m/s, rad/s): 30 % of the
/// largest nominal speed of any behaviour (0.5).
pub const ZERO_TOLERANCE: f64 = 0.15;
/// Gesture accuracy: hand-trajectory correlation at least this.
pub const HAND_CORRELATION_MIN: f64 = 0.7;

/// Whether behaviour `b` was done, from a rollout's or a segment's figures: no fall; walking
/// behaviours (and standing) at the commanded velocity ([`VELOCITY_TOLERANCE`],
/// [`ZERO_TOLERANCE`]); gestures with the hand trajectory correlated ≥
/// [`HAND_CORRELATION_MIN`] with the script.
pub fn did_behaviour(
    b: &crate::teacher::Behaviour,
    fell: bool,
    achieved: Option<[f64; 3]>,
    hand_correlation: Option<f64>,
) -> bool {
    if fell {
        return false;
    }
    let walking = b.gesture.is_none() || b.command != [0.0; 3];
    let vel_ok = achieved.is_some_and(|a| {
        (0..3).all(|i| {
            let c = b.command[i];
            if c.abs() < 1e-9 {
                a[i].abs() <= ZERO_TOLERANCE
            } else {
                a[i].signum() == c.signum() && (a[i] - c).abs() <= VELOCITY_TOLERANCE * c.abs()
            }
        })
    });
    let gesture_ok =
        b.gesture.is_none() || hand_correlation.is_some_and(|c| c >= HAND_CORRELATION_MIN);
    (!walking || vel_ok) && gesture_ok
}

/// A move in the wrong direction counts from this speed (m/s or rad/s): standing sway is not.
pub const OPPOSITE_MIN_SPEED: f64 = 0.1;

/// Whether a rollout went against its instruction: for each component the behaviour commands
/// (forward vs backward, left vs right, turning left vs right), the achieved value has the
/// other sign and at least [`OPPOSITE_MIN_SPEED`]. The goal is never.
pub fn opposite_direction(command: [f64; 3], achieved: Option<[f64; 3]>) -> bool {
    achieved.is_some_and(|a| {
        (0..3).any(|i| {
            command[i].abs() > 1e-9
                && a[i].signum() != command[i].signum()
                && a[i].abs() >= OPPOSITE_MIN_SPEED
        })
    })
}

/// Cosine similarity of two trajectories at the best lag of `a` within ±`max_lag` ticks.
pub fn best_lag_similarity(a: &[[f64; 6]], b: &[[f64; 6]], max_lag: usize) -> Option<f64> {
    let n = a.len().min(b.len());
    let dot = |x: &[f64; 6], y: &[f64; 6]| (0..6).map(|i| x[i] * y[i]).sum::<f64>();
    let mut best: Option<f64> = None;
    for lag in -(max_lag as i64)..=max_lag as i64 {
        let (mut ab, mut aa, mut bb) = (0.0, 0.0, 0.0);
        for (k, y) in b.iter().enumerate().take(n) {
            let j = k as i64 + lag;
            if j < 0 || j as usize >= n {
                continue;
            }
            let x = &a[j as usize];
            ab += dot(x, y);
            aa += dot(x, x);
            bb += dot(y, y);
        }
        if aa > 1e-12 && bb > 1e-12 {
            let c = ab / (aa * bb).sqrt();
            best = Some(best.map_or(c, |v: f64| v.max(c)));
        }
    }
    best
}

pub fn peak_mean(v: &[f64]) -> (f64, f64) {
    let peak = v.iter().copied().fold(0.0, f64::max);
    let mean = if v.is_empty() {
        0.0
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    };
    (peak, mean)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn opposite_is_the_other_sign_at_walking_speed() {
        assert!(opposite_direction([-0.3, 0.0, 0.0], Some([0.3, 0.0, 0.0])));
        assert!(!opposite_direction(
            [-0.3, 0.0, 0.0],
            Some([-0.2, 0.05, 0.0])
        ));
        assert!(
            !opposite_direction([-0.3, 0.0, 0.0], Some([0.05, 0.0, 0.0])),
            "sway"
        );
        assert!(opposite_direction([0.0, 0.3, 0.0], Some([0.0, -0.2, 0.0])));
        assert!(
            !opposite_direction([0.0, 0.0, 0.0], Some([0.4, 0.0, 0.0])),
            "stand"
        );
        assert!(!opposite_direction([0.5, 0.0, 0.0], None));
    }
}
