//! `/tf` and `/tf_static` from a robot state, as `robot_state_publisher` sends them: world →
//! pelvis (the simulator's ground truth where it has it) and every URDF joint at its measured
//! angle; fixed joints once on `/tf_static`.

use daji_control::kinematics::{JointFrames, LinkTransform};
use daji_msgs::ros::{Quaternion, StdHeader, TfMessage, Time, TransformStamped, Vector3};
use daji_msgs::RobotState;

/// `params.urdf` of a node that publishes `/robot_description` and `/tf` (the bridge, the
/// recorder): "" leaves them out, anything else must be a file (relative to the graph file).
pub fn check_urdf(
    urdf: &str,
    base: &std::path::Path,
) -> Result<(), daji_runtime::kind::ParamError> {
    let path = base.join(urdf);
    if urdf.is_empty() || path.is_file() {
        return Ok(());
    }
    Err(daji_runtime::kind::ParamError::new(
        "urdf",
        format!(
            "{}: file not found (the robot's URDF for /robot_description and /tf; \"\" leaves them out)",
            path.display()
        ),
    ))
}

/// Which joints a message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Joints {
    /// Every joint (a bag's `/tf`, which has no `/tf_static`).
    All,
    /// Only motor-driven joints (`/tf` beside a `/tf_static`).
    Moving,
}

fn stamped(stamp: Time, parent: &str, child: &str, t: [f64; 3], r: [f64; 4]) -> TransformStamped {
    TransformStamped {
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
    }
}

fn joint(stamp: Time, l: LinkTransform<'_>) -> TransformStamped {
    stamped(stamp, l.parent, l.child, l.translation, l.rotation_xyzw)
}

/// `/tf` for one state: world → root link from the simulator's ground truth (when it has it),
/// and `joints` of the URDF at the measured angles.
pub fn tf_message(s: &RobotState, frames: Option<&JointFrames>, joints: Joints) -> TfMessage {
    let stamp = Time::from_ns(s.header.stamp_ns);
    let mut out = Vec::new();
    let p = &s.privileged;
    if p.valid != 0 {
        let [w, x, y, z] = p.base_quat_wxyz.map(|v| v as f64);
        let root = frames.map_or("pelvis", |f| f.root.as_str());
        out.push(stamped(
            stamp,
            "world",
            root,
            p.base_pos.map(|v| v as f64),
            [x, y, z, w],
        ));
    }
    if let Some(f) = frames {
        out.extend(
            f.transforms(&s.joints.q)
                .filter(|l| joints == Joints::All || l.moving)
                .map(|l| joint(stamp, l)),
        );
    }
    TfMessage { transforms: out }
}

/// `/tf_static`: the URDF's fixed joints (sent once, transient local).
pub fn tf_static_message(frames: &JointFrames, stamp_ns: u64) -> TfMessage {
    let q = [0.0f32; daji_msgs::NUM_JOINTS];
    TfMessage {
        transforms: frames
            .transforms(&q)
            .filter(|l| !l.moving)
            .map(|l| joint(Time::from_ns(stamp_ns), l))
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use daji_msgs::Message;

    #[test]
    fn tf_and_tf_static_split_the_g1_joints() {
        let urdf = std::fs::read_to_string(daji_msgs::assets::g1_urdf()).unwrap();
        let f = JointFrames::from_urdf(&urdf).unwrap();
        let mut s = RobotState::zeroed();
        s.privileged.valid = 1;
        s.privileged.base_quat_wxyz = [1.0, 0.0, 0.0, 0.0];
        let moving = tf_message(&s, Some(&f), Joints::Moving);
        let all = tf_message(&s, Some(&f), Joints::All);
        let fixed = tf_static_message(&f, 0);
        assert_eq!(moving.transforms.len(), 1 + daji_msgs::NUM_JOINTS);
        assert!(!fixed.transforms.is_empty());
        assert_eq!(
            all.transforms.len(),
            moving.transforms.len() + fixed.transforms.len()
        );
        assert_eq!(moving.transforms[0].child_frame_id, "pelvis");
    }
}
