//! `RobotState`: what the robot (simulated or real) measured at one control tick.

use crate::ros::{
    daji_header, std_header, Imu, JointState, Quaternion, RobotStateMsg, RosConversionError,
    StdHeader, Time, Vector3,
};
use crate::{impl_message, Header, ZeroCopySend, JOINT_NAMES, NUM_JOINTS};

/// Where a [`RobotState`] came from.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StateSource {
    Simulation = 0,
    Hardware = 1,
    Replay = 2,
}

/// Per-joint measurements in motor order.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/JointStateArrays/v1")]
pub struct JointStateArrays {
    /// Joint positions, rad.
    pub q: [f32; NUM_JOINTS],
    /// Joint velocities, rad/s.
    pub dq: [f32; NUM_JOINTS],
    /// Measured joint torques, N·m.
    pub tau: [f32; NUM_JOINTS],
}

/// The pelvis IMU.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/ImuState/v1")]
pub struct ImuState {
    /// Orientation quaternion (w, x, y, z), world ← pelvis.
    pub quat_wxyz: [f32; 4],
    /// Angular velocity in the IMU frame, rad/s.
    pub gyro: [f32; 3],
    /// Linear acceleration in the IMU frame (includes gravity), m/s².
    pub acc: [f32; 3],
}

/// Ground truth that only a simulator (or motion capture) knows. A policy must not read it at
/// deployment; it is here for evaluation, training labels and the `/tf` of recordings.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/Privileged/v1")]
pub struct Privileged {
    /// 1 when the fields below hold ground truth, 0 when unknown (real hardware).
    pub valid: u32,
    /// Base (pelvis) position in the world frame, m.
    pub base_pos: [f32; 3],
    /// Base orientation (w, x, y, z) in the world frame.
    pub base_quat_wxyz: [f32; 4],
    /// Base linear velocity in the world frame, m/s.
    pub base_lin_vel: [f32; 3],
    /// Base angular velocity in the base frame, rad/s.
    pub base_ang_vel: [f32; 3],
}

/// One measurement of the whole robot.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/RobotState/v1")]
pub struct RobotState {
    pub header: Header,
    /// Simulation or hardware clock at the measurement, ns (sim: starts at 0 on reset).
    pub robot_time_ns: u64,
    /// Control tick counter of the source.
    pub tick: u64,
    /// A [`StateSource`] value.
    pub source: u32,
    pub joints: JointStateArrays,
    pub imu: ImuState,
    pub privileged: Privileged,
}
impl_message!(
    RobotState,
    "daji/RobotState/v1",
    kind = 1,
    version = 1,
    queue = 4,
    history = 1
);

impl RobotState {
    pub fn source(&self) -> Option<StateSource> {
        match self.source {
            0 => Some(StateSource::Simulation),
            1 => Some(StateSource::Hardware),
            2 => Some(StateSource::Replay),
            _ => None,
        }
    }

    /// True when every measured value is finite (a NaN from a driver must not reach a policy).
    pub fn is_finite(&self) -> bool {
        let j = &self.joints;
        j.q.iter()
            .chain(&j.dq)
            .chain(&j.tau)
            .chain(&self.imu.quat_wxyz)
            .chain(&self.imu.gyro)
            .chain(&self.imu.acc)
            .all(|v| v.is_finite())
    }

    /// Lossless ROS 2 mapping: `daji_msgs/RobotState` (bags, replay).
    pub fn to_ros(&self) -> RobotStateMsg {
        let p = &self.privileged;
        RobotStateMsg {
            header: std_header(&self.header),
            format: self.header.format,
            seq: self.header.seq,
            robot_time_ns: self.robot_time_ns,
            tick: self.tick,
            source: self.source,
            q: self.joints.q,
            dq: self.joints.dq,
            tau: self.joints.tau,
            imu_quat_wxyz: self.imu.quat_wxyz,
            imu_gyro: self.imu.gyro,
            imu_acc: self.imu.acc,
            privileged_valid: p.valid,
            base_pos: p.base_pos,
            base_quat_wxyz: p.base_quat_wxyz,
            base_lin_vel: p.base_lin_vel,
            base_ang_vel: p.base_ang_vel,
        }
    }

    /// Inverse of [`Self::to_ros`], bit for bit; refuses another layout version.
    pub fn from_ros(m: &RobotStateMsg) -> Result<Self, RosConversionError> {
        use crate::Message;
        let mut s = Self::zeroed();
        s.header = daji_header::<Self>(&m.header, m.format, m.seq)?;
        s.robot_time_ns = m.robot_time_ns;
        s.tick = m.tick;
        s.source = m.source;
        s.joints = JointStateArrays {
            q: m.q,
            dq: m.dq,
            tau: m.tau,
        };
        s.imu = ImuState {
            quat_wxyz: m.imu_quat_wxyz,
            gyro: m.imu_gyro,
            acc: m.imu_acc,
        };
        s.privileged = Privileged {
            valid: m.privileged_valid,
            base_pos: m.base_pos,
            base_quat_wxyz: m.base_quat_wxyz,
            base_lin_vel: m.base_lin_vel,
            base_ang_vel: m.base_ang_vel,
        };
        Ok(s)
    }

    /// ROS 2 mapping: `sensor_msgs/JointState` (motor order, G1 joint names) for `/joint_states`.
    pub fn to_joint_state(&self) -> JointState {
        JointState {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: String::new(),
            },
            name: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            position: self.joints.q.iter().map(|&v| v as f64).collect(),
            velocity: self.joints.dq.iter().map(|&v| v as f64).collect(),
            effort: self.joints.tau.iter().map(|&v| v as f64).collect(),
        }
    }

    /// ROS 2 mapping: `sensor_msgs/Imu` for `/imu`, frame `imu_link`; covariances unknown (-1 in
    /// element 0 would mean "no data": we do have data, so they are all 0 = unknown).
    pub fn to_imu(&self) -> Imu {
        let [w, x, y, z] = self.imu.quat_wxyz.map(|v| v as f64);
        let v3 = |a: [f32; 3]| Vector3 {
            x: a[0] as f64,
            y: a[1] as f64,
            z: a[2] as f64,
        };
        Imu {
            header: StdHeader {
                stamp: Time::from_ns(self.header.stamp_ns),
                frame_id: "imu_link".into(),
            },
            orientation: Quaternion { x, y, z, w },
            orientation_covariance: [0.0; 9],
            angular_velocity: v3(self.imu.gyro),
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: v3(self.imu.acc),
            linear_acceleration_covariance: [0.0; 9],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Message;

    #[test]
    fn joint_state_mapping_keeps_motor_order() {
        let mut s = RobotState::zeroed();
        for i in 0..NUM_JOINTS {
            s.joints.q[i] = i as f32 * 0.1;
            s.joints.dq[i] = -(i as f32);
            s.joints.tau[i] = 2.0 * i as f32;
        }
        s.header.stamp_ns = 1_500_000_001;
        let js = s.to_joint_state();
        assert_eq!(js.name.len(), 29);
        assert_eq!(js.name[3], "left_knee_joint");
        assert_eq!(js.name[28], "right_wrist_yaw_joint");
        assert!((js.position[7] - 0.7).abs() < 1e-6);
        assert_eq!(js.velocity[5], -5.0);
        assert_eq!(js.effort[10], 20.0);
        assert_eq!(
            js.header.stamp,
            Time {
                sec: 1,
                nanosec: 500_000_001
            }
        );
    }

    #[test]
    fn imu_mapping_reorders_quaternion() {
        let mut s = RobotState::zeroed();
        s.imu.quat_wxyz = [0.5, 0.1, 0.2, 0.3];
        s.imu.gyro = [1.0, 2.0, 3.0];
        s.imu.acc = [0.0, 0.0, 9.81];
        let imu = s.to_imu();
        assert_eq!(imu.orientation.w, 0.5);
        assert!((imu.orientation.x - 0.1).abs() < 1e-7);
        assert!((imu.orientation.z - 0.3).abs() < 1e-7);
        assert_eq!(imu.angular_velocity.y, 2.0);
        assert!((imu.linear_acceleration.z - 9.81).abs() < 1e-6);
    }

    #[test]
    fn non_finite_state_is_detected() {
        let mut s = RobotState::zeroed();
        assert!(s.is_finite());
        s.joints.dq[4] = f32::NAN;
        assert!(!s.is_finite());
    }
}
