//! `/tf` from a robot state: world → pelvis (the simulator's ground truth where it has it)
//! and every URDF joint at its measured angle.

use daji_msgs::ros::{Quaternion, StdHeader, TfMessage, Time, TransformStamped, Vector3};
use daji_msgs::RobotState;

/// `/tf` for one state: world → pelvis from the simulator's ground truth (when it has it), and
/// every URDF joint's parent → child transform at the measured angles.
pub(crate) fn tf_message(
    s: &RobotState,
    frames: Option<&daji_control::kinematics::JointFrames>,
) -> TfMessage {
    let stamp = Time::from_ns(s.header.stamp_ns);
    let tf = |parent: &str, child: &str, t: [f64; 3], r: [f64; 4]| TransformStamped {
        header: StdHeader {
            stamp,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        translation: Vector3 {
            x: t[0],
            y: t[1],
            z: t[2],
        },
        rotation: Quaternion {
            x: r[0],
            y: r[1],
            z: r[2],
            w: r[3],
        },
    };
    let mut out = Vec::new();
    let p = &s.privileged;
    if p.valid != 0 {
        let [w, x, y, z] = p.base_quat_wxyz.map(|v| v as f64);
        let root = frames.map_or("pelvis", |f| f.root.as_str());
        out.push(tf(
            "world",
            root,
            p.base_pos.map(|v| v as f64),
            [x, y, z, w],
        ));
    }
    if let Some(f) = frames {
        out.extend(
            f.transforms(&s.joints.q)
                .map(|(pa, ch, t, r)| tf(pa, ch, t, r)),
        );
    }
    TfMessage { transforms: out }
}
