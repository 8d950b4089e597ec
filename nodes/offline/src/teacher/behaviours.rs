//! The behaviours the teacher performs: a velocity command and an optional arm gesture each,
//! with the gestures' poses.

use serde::Serialize;

/// Motor indices of the arms (left then right: shoulder pitch, roll, yaw, elbow, wrist roll,
/// pitch, yaw).
pub const ARM_START: usize = 15;

pub const ARM_JOINTS: usize = 14;

/// Gestures blend in and out over this long, s.
pub const GESTURE_BLEND_S: f64 = 1.0;

/// Scripted upper-body behaviours (targets from `docs/teachers.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Gesture {
    WaveRight,
    WaveLeft,
    /// Both arms raised overhead.
    RaiseArms,
    Clap,
    TPose,
}

/// Mirror of a right-arm target to the left arm (and back).
pub(super) fn mirror(a: [f32; 7]) -> [f32; 7] {
    [a[0], -a[1], -a[2], a[3], -a[4], a[5], -a[6]]
}

impl Gesture {
    /// Arm joint targets (left arm then right arm) at `t` s into the gesture.
    pub fn arm_targets(self, t: f64, default_arms: &[f32; ARM_JOINTS]) -> [f32; ARM_JOINTS] {
        let tau = std::f64::consts::TAU;
        let left_default: [f32; 7] = std::array::from_fn(|i| default_arms[i]);
        let right_default: [f32; 7] = std::array::from_fn(|i| default_arms[7 + i]);
        let (left, right) = match self {
            Gesture::WaveRight | Gesture::WaveLeft => {
                let r = [
                    -2.25,
                    -0.5,
                    (-0.2 + 0.4 * (tau * t / 1.2).sin()) as f32,
                    0.3,
                    0.0,
                    0.0,
                    0.0,
                ];
                if self == Gesture::WaveRight {
                    (left_default, r)
                } else {
                    (mirror(r), right_default)
                }
            }
            Gesture::RaiseArms => {
                let p = (-2.9 + 0.15 * (tau * t / 3.0).sin()) as f32;
                let r = [p, -0.5, 0.0, 1.35, 0.0, 0.0, 0.0];
                (mirror(r), r)
            }
            Gesture::Clap => {
                let s = (1.0 - (tau * t / 1.0).cos()) / 2.0;
                let r = [-1.7, (-0.6 * (1.0 - s)) as f32, 0.0, 1.15, 0.0, 0.0, 0.0];
                (mirror(r), r)
            }
            Gesture::TPose => {
                let roll = (1.95 + 0.15 * (tau * t / 3.0).sin()) as f32;
                let r = [0.0, -roll, 0.0, 1.5, 0.0, 0.0, 0.0];
                (mirror(r), r)
            }
        };
        std::array::from_fn(|i| if i < 7 { left[i] } else { right[i - 7] })
    }
}

/// A behaviour: a velocity command for the walker and an optional gesture.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Behaviour {
    pub name: &'static str,
    pub command: [f64; 3],
    pub gesture: Option<Gesture>,
}

pub(super) const fn b(
    name: &'static str,
    command: [f64; 3],
    gesture: Option<Gesture>,
) -> Behaviour {
    Behaviour {
        name,
        command,
        gesture,
    }
}

/// Every behaviour the teacher demonstrates (and DAJI-Flow learns to ask for).
pub const BEHAVIOURS: &[Behaviour] = &[
    b("stand", [0.0, 0.0, 0.0], None),
    b("walk_forward", [0.5, 0.0, 0.0], None),
    b("walk_backward", [-0.3, 0.0, 0.0], None),
    b("turn_left", [0.0, 0.0, 0.5], None),
    b("turn_right", [0.0, 0.0, -0.5], None),
    b("sidestep_left", [0.0, 0.3, 0.0], None),
    b("sidestep_right", [0.0, -0.3, 0.0], None),
    b("walk_circle", [0.4, 0.0, 0.4], None),
    b("wave_right", [0.0, 0.0, 0.0], Some(Gesture::WaveRight)),
    b("wave_left", [0.0, 0.0, 0.0], Some(Gesture::WaveLeft)),
    b("raise_arms", [0.0, 0.0, 0.0], Some(Gesture::RaiseArms)),
    b("clap", [0.0, 0.0, 0.0], Some(Gesture::Clap)),
    b("t_pose", [0.0, 0.0, 0.0], Some(Gesture::TPose)),
    b("walk_and_wave", [0.4, 0.0, 0.0], Some(Gesture::WaveRight)),
];

pub fn behaviour(name: &str) -> Option<&'static Behaviour> {
    BEHAVIOURS.iter().find(|b| b.name == name)
}
