//! The composite teacher that DAJI-Act is distilled from (paper Sec. 3.2, with the privileged
//! teacher replaced by real pretrained policies): the holosoma G1 walker on legs and waist,
//! following a velocity command, and scripted arm gestures on the arms.
//!
//! Composition ("hide", measured in `docs/teachers.md`): the walker is shown the
//! arms at their default pose at rest and its arm actions are ignored; the arm PD targets are
//! the script's pose plus a static gravity offset τ_g/kp (without it the arms sag 0.1–0.4 rad).
//! Commands switch hard; gestures blend over [`GESTURE_BLEND_S`].
//!
//! The same scripted references give DAJI-Act's training-only reference observation o_ref
//! ([`Reference::o_ref`]): per control tick, the commanded velocity, the walker's gait phase
//! and the arm targets with their velocities, at the paper's future and past offsets.

mod behaviours;
mod composite;
mod reference;
mod reference_act;

pub use behaviours::{
    behaviour, Behaviour, Gesture, ARM_JOINTS, ARM_START, BEHAVIOURS, GESTURE_BLEND_S,
};
pub use composite::{is_sidestep, CompositeTeacher, SidestepTeacher};
pub use reference::{
    encode_reference, reference_from_spec, stop_latent, Reference, Script, ARM_VEL_SCALE, REF_DIM,
    REF_FRAME, REF_OFFSETS,
};
pub use reference_act::ReferenceAct;

#[cfg(test)]
mod tests {
    use super::behaviours::mirror;
    use super::*;
    use daji_control::obs::GaitPhase;
    use daji_msgs::NUM_JOINTS;

    fn default_q() -> [f32; NUM_JOINTS] {
        let mut q = [0.0f32; NUM_JOINTS];
        q[ARM_START..ARM_START + 7].copy_from_slice(&[0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0]);
        q[ARM_START + 7..].copy_from_slice(&[0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0]);
        q
    }

    #[test]
    fn left_gestures_mirror_the_right_ones_and_keep_the_other_arm_at_default() {
        let d = default_q();
        let arms: [f32; ARM_JOINTS] = std::array::from_fn(|i| d[ARM_START + i]);
        for t in [0.0, 0.3, 1.7] {
            let r = Gesture::WaveRight.arm_targets(t, &arms);
            let l = Gesture::WaveLeft.arm_targets(t, &arms);
            let right: [f32; 7] = std::array::from_fn(|i| r[7 + i]);
            let left: [f32; 7] = std::array::from_fn(|i| l[i]);
            assert_eq!(mirror(right), left, "t = {t}");
            assert_eq!(
                &r[..7],
                &arms[..7],
                "waving right leaves the left arm alone"
            );
            assert_eq!(&l[7..], &arms[7..]);
        }
        // Both-arm gestures are symmetric.
        for g in [Gesture::RaiseArms, Gesture::Clap, Gesture::TPose] {
            let a = g.arm_targets(0.4, &arms);
            let left: [f32; 7] = std::array::from_fn(|i| a[i]);
            let right: [f32; 7] = std::array::from_fn(|i| a[7 + i]);
            assert_eq!(mirror(right), left, "{g:?}");
        }
    }

    #[test]
    fn o_ref_holds_frames_at_the_paper_offsets_with_blended_gestures() {
        let script = Script {
            segments: vec![
                (0.0, behaviour("walk_forward").unwrap()),
                (2.0, behaviour("raise_arms").unwrap()),
            ],
        };
        let dt = 0.02;
        let gait = GaitPhase::new(
            1.0,
            dt,
            [0.0, std::f64::consts::PI],
            [std::f64::consts::PI; 2],
            0.01,
        );
        let r = Reference::new(script, 300, dt, Some(gait), &default_q());
        assert_eq!(REF_DIM, 385);
        let mut o = vec![0.0; REF_DIM];
        let mut f = vec![0.0; REF_FRAME];
        let k = 100; // t = 2.0 s: the switch
        r.o_ref(k, &mut o);
        for (j, &off) in REF_OFFSETS.iter().enumerate() {
            r.frame(k as i64 + off, &mut f);
            assert_eq!(
                &o[j * REF_FRAME..(j + 1) * REF_FRAME],
                &f[..],
                "offset {off}"
            );
        }
        // Offset +1 already holds the new command (stand: 0), offset −1 still walks.
        assert_eq!(o[REF_FRAME], 0.0);
        assert_eq!(o[5 * REF_FRAME], 0.5);
        // The walker's clock: pinned to (π, π) while standing, advancing while walking.
        assert!((r.phase[k + 1][0] - std::f64::consts::PI).abs() < 1e-12);
        assert!((r.phase[1][0] - 2.0 * 2.0 * std::f64::consts::PI * dt).abs() < 1e-9);
        // The raise blends over 1 s: halfway there at t = 2.5 s, there at 3 s.
        let full = Gesture::RaiseArms
            .arm_targets(1.0, &std::array::from_fn(|i| default_q()[ARM_START + i]));
        let d0 = default_q()[ARM_START];
        let half = r.arms[125][0];
        let x = 0.5f32;
        let full_125 = Gesture::RaiseArms
            .arm_targets(0.5, &std::array::from_fn(|i| default_q()[ARM_START + i]))[0];
        assert!((half - (d0 + x * (full_125 - d0))).abs() < 1e-5, "{half}");
        assert!((r.arms[150][0] - full[0]).abs() < 1e-5);
        // Arm velocities are the scaled finite difference; reference ends clamp.
        r.frame(126, &mut f);
        let v = (r.arms[126][0] - r.arms[125][0]) / dt as f32 * ARM_VEL_SCALE;
        assert!((f[7 + ARM_JOINTS] - v).abs() < 1e-4);
        let mut a = vec![0.0; REF_FRAME];
        r.frame(-5, &mut a);
        r.frame(0, &mut f);
        assert_eq!(a, f);
    }
}
