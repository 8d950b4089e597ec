//! The G1's standing posture and the stiff gains that hold it: shared by the simulator (its
//! initial pose), the posture node and the hardware bridge's safe hold.

use crate::NUM_JOINTS;

/// The G1 standing pose used by the pretrained walking policies (motor order).
pub const G1_STAND_Q: [f64; NUM_JOINTS] = [
    -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, // left leg
    -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, // right leg
    0.0, 0.0, 0.0, // waist
    0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0, // left arm
    0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0, // right arm
];

/// Stiff PD gains (kp) that hold the free-base G1 model standing at [`G1_STAND_Q`]
/// (measured: it stands for 10 s; typical RL gains, ankle kp 40, fall within ~1.5 s).
pub const G1_STIFF_KP: [f64; NUM_JOINTS] = [
    200.0, 200.0, 200.0, 300.0, 300.0, 300.0, // left leg
    200.0, 200.0, 200.0, 300.0, 300.0, 300.0, // right leg
    200.0, 200.0, 200.0, // waist
    40.0, 40.0, 40.0, 40.0, 20.0, 20.0, 20.0, // left arm
    40.0, 40.0, 40.0, 40.0, 20.0, 20.0, 20.0, // right arm
];

/// Velocity gains (kd) matching [`G1_STIFF_KP`].
pub const G1_STIFF_KD: [f64; NUM_JOINTS] = [
    2.0, 2.0, 2.0, 4.0, 2.0, 2.0, // left leg
    2.0, 2.0, 2.0, 4.0, 2.0, 2.0, // right leg
    5.0, 5.0, 5.0, // waist
    1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, // left arm
    1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5, // right arm
];
