//! Orientation of a body along a URDF joint chain, from the base orientation and the joint
//! angles (the torso of the G1 for whole-body tracking policies).

use daji_msgs::{JOINT_NAMES, NUM_JOINTS};
use nalgebra::{Unit, UnitQuaternion, Vector3};

/// One joint of a chain: its fixed origin rotation, its axis and the daji motor driving it
/// (None for a fixed joint).
type Link = (UnitQuaternion<f64>, Unit<Vector3<f64>>, Option<usize>);

/// The revolute joints from a root link to a tip link.
#[derive(Debug, Clone)]
pub struct Chain {
    /// From root to tip.
    links: Vec<Link>,
}

impl Chain {
    /// Parses `urdf` and collects the joints from `root` to `tip`.
    pub fn from_urdf(urdf: &str, root: &str, tip: &str) -> Result<Self, String> {
        let robot =
            urdf_rs::read_from_string(urdf).map_err(|e| format!("cannot parse the URDF: {e}"))?;
        let mut links = Vec::new();
        let mut at = tip.to_string();
        while at != root {
            let j = robot
                .joints
                .iter()
                .find(|j| j.child.link == at)
                .ok_or_else(|| {
                    format!(
                        "URDF: no joint leads to link '{at}' on the way from '{root}' to '{tip}'"
                    )
                })?;
            let [r, p, y] = j.origin.rpy.0;
            let fixed = UnitQuaternion::from_euler_angles(r, p, y);
            let axis = Unit::new_normalize(Vector3::from(j.axis.xyz.0));
            let motor = match j.joint_type {
                urdf_rs::JointType::Fixed => None,
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => Some(
                    JOINT_NAMES
                        .iter()
                        .position(|n| *n == j.name)
                        .ok_or_else(|| {
                            format!("URDF joint '{}' is not one of daji's motors", j.name)
                        })?,
                ),
                ref t => {
                    return Err(format!(
                        "URDF joint '{}' is {t:?}; only revolute and fixed joints are supported",
                        j.name
                    ))
                }
            };
            links.push((fixed, axis, motor));
            at = j.parent.link.clone();
        }
        links.reverse();
        Ok(Self { links })
    }

    /// The tip's orientation given the root's (w, x, y, z) and the joint angles.
    pub fn orientation(&self, root_wxyz: [f32; 4], q: &[f32; NUM_JOINTS]) -> UnitQuaternion<f64> {
        let [w, x, y, z] = root_wxyz.map(|v| v as f64);
        let mut r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        for (fixed, axis, motor) in &self.links {
            r *= fixed;
            if let Some(i) = motor {
                r *= UnitQuaternion::from_axis_angle(axis, q[*i] as f64);
            }
        }
        r
    }
}

/// Position limits (lower, upper) of daji's 29 motors from a URDF, in motor order.
pub fn joint_limits(urdf: &str) -> Result<[(f32, f32); NUM_JOINTS], String> {
    let robot =
        urdf_rs::read_from_string(urdf).map_err(|e| format!("cannot parse the URDF: {e}"))?;
    let mut out = [(0.0f32, 0.0f32); NUM_JOINTS];
    for (i, name) in JOINT_NAMES.iter().enumerate() {
        let j = robot
            .joints
            .iter()
            .find(|j| j.name == *name)
            .ok_or_else(|| format!("URDF has no joint '{name}' (daji motor {i})"))?;
        let (lo, hi) = (j.limit.lower, j.limit.upper);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(format!(
                "URDF joint '{name}' has no usable position limits ({lo}, {hi})"
            ));
        }
        out[i] = (lo as f32, hi as f32);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn g1_torso_follows_the_waist_joints() {
        let urdf = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../robots/g1/g1_29dof.urdf"
        ))
        .unwrap();
        let c = Chain::from_urdf(&urdf, "pelvis", "torso_link").unwrap();
        assert_eq!(c.links.len(), 3);
        let mut q = [0.0f32; NUM_JOINTS];
        let id = c.orientation([1.0, 0.0, 0.0, 0.0], &q);
        assert!(id.angle() < 1e-12);
        q[12] = 0.5; // waist yaw
        let r = c.orientation([1.0, 0.0, 0.0, 0.0], &q);
        assert!((r.euler_angles().2 - 0.5).abs() < 1e-6);
        assert!(Chain::from_urdf(&urdf, "pelvis", "no_such_link").is_err());
    }
}

/// One URDF joint: parent link, child link, origin translation, origin rotation, axis, motor.
type JointFrame = (
    String,
    String,
    [f64; 3],
    UnitQuaternion<f64>,
    Unit<Vector3<f64>>,
    Option<usize>,
);

/// Every URDF joint as a parent → child transform (origin, then rotation about the axis by the
/// motor angle): what `robot_state_publisher` sends on `/tf`, so Foxglove and RViz can pose the
/// robot model from `/robot_description`.
#[derive(Debug, Clone)]
pub struct JointFrames {
    /// (parent link, child link, origin translation, origin rotation, axis, motor).
    joints: Vec<JointFrame>,
    pub root: String,
}

impl JointFrames {
    pub fn from_urdf(urdf: &str) -> Result<Self, String> {
        let robot =
            urdf_rs::read_from_string(urdf).map_err(|e| format!("cannot parse the URDF: {e}"))?;
        let mut joints = Vec::new();
        for j in &robot.joints {
            let [r, p, y] = j.origin.rpy.0;
            let motor = JOINT_NAMES.iter().position(|n| *n == j.name);
            let moving = !matches!(j.joint_type, urdf_rs::JointType::Fixed);
            joints.push((
                j.parent.link.clone(),
                j.child.link.clone(),
                j.origin.xyz.0,
                UnitQuaternion::from_euler_angles(r, p, y),
                Unit::new_normalize(Vector3::from(j.axis.xyz.0)),
                motor.filter(|_| moving),
            ));
        }
        let root = robot
            .links
            .iter()
            .map(|l| l.name.clone())
            .find(|l| !robot.joints.iter().any(|j| &j.child.link == l))
            .ok_or("URDF: no root link")?;
        Ok(Self { joints, root })
    }

    /// Every joint at angles `q`: what `/tf` (moving joints) and `/tf_static` (fixed ones) carry.
    pub fn transforms<'a>(
        &'a self,
        q: &'a [f32; NUM_JOINTS],
    ) -> impl Iterator<Item = LinkTransform<'a>> + 'a {
        self.joints.iter().map(move |(p, c, xyz, rot, axis, m)| {
            let r = match m {
                Some(i) => rot * UnitQuaternion::from_axis_angle(axis, q[*i] as f64),
                None => *rot,
            };
            let v = r.quaternion().coords;
            LinkTransform {
                parent: p,
                child: c,
                translation: *xyz,
                rotation_xyzw: [v.x, v.y, v.z, v.w],
                moving: m.is_some(),
            }
        })
    }

    /// How many joints move with a motor (the rest are fixed).
    pub fn moving_joints(&self) -> usize {
        self.joints.iter().filter(|j| j.5.is_some()).count()
    }
}

/// One URDF joint's parent → child transform.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkTransform<'a> {
    pub parent: &'a str,
    pub child: &'a str,
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
    /// Driven by a motor (else a fixed joint: `/tf_static`).
    pub moving: bool,
}

#[cfg(test)]
mod frame_tests {
    use super::*;

    #[test]
    fn g1_joint_frames_cover_every_motor() {
        let urdf = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../robots/g1/g1_29dof.urdf"
        ))
        .unwrap();
        let f = JointFrames::from_urdf(&urdf).unwrap();
        assert_eq!(f.root, "pelvis");
        let mut q = [0.0f32; NUM_JOINTS];
        assert_eq!(f.moving_joints(), NUM_JOINTS);
        let knee = JOINT_NAMES
            .iter()
            .position(|n| *n == "left_knee_joint")
            .unwrap();
        let before: Vec<_> = f.transforms(&q).map(|t| t.rotation_xyzw).collect();
        q[knee] = 1.0;
        let after: Vec<_> = f.transforms(&q).map(|t| t.rotation_xyzw).collect();
        assert_eq!(
            before.iter().zip(&after).filter(|(a, b)| a != b).count(),
            1,
            "one joint moved"
        );
    }
}
