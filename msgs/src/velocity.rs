//! `VelocityCommand`: the base velocity a walking controller is asked to follow.

use crate::ros::{daji_header, std_header, RosConversionError, Twist, Vector3, VelocityCommandMsg};
use crate::{impl_message, Header, ZeroCopySend};

#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("daji/VelocityCommand/v1")]
pub struct VelocityCommand {
    pub header: Header,
    /// Forward velocity in the robot's heading frame, m/s.
    pub vx: f32,
    /// Leftward velocity, m/s.
    pub vy: f32,
    /// Yaw rate, rad/s (counter-clockwise seen from above).
    pub yaw_rate: f32,
    pub reserved: u32,
}
impl_message!(
    VelocityCommand,
    "daji/VelocityCommand/v1",
    kind = 7,
    version = 1,
    queue = 8,
    history = 1
);

impl VelocityCommand {
    /// Lossless ROS 2 mapping: `daji_msgs/VelocityCommand` (bags, replay).
    pub fn to_daji_ros(&self) -> VelocityCommandMsg {
        VelocityCommandMsg {
            header: std_header(&self.header),
            format: self.header.format,
            seq: self.header.seq,
            vx: self.vx,
            vy: self.vy,
            yaw_rate: self.yaw_rate,
        }
    }

    pub fn from_daji_ros(m: &VelocityCommandMsg) -> Result<Self, RosConversionError> {
        use crate::Message;
        let mut v = Self::zeroed();
        v.header = daji_header::<Self>(&m.header, m.format, m.seq)?;
        v.vx = m.vx;
        v.vy = m.vy;
        v.yaw_rate = m.yaw_rate;
        Ok(v)
    }

    pub fn is_finite(&self) -> bool {
        self.vx.is_finite() && self.vy.is_finite() && self.yaw_rate.is_finite()
    }

    /// ROS 2 mapping: `geometry_msgs/Twist` (linear.x, linear.y, angular.z).
    pub fn to_ros(&self) -> Twist {
        Twist {
            linear: Vector3 {
                x: self.vx as f64,
                y: self.vy as f64,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: self.yaw_rate as f64,
            },
        }
    }

    /// Inverse of [`Self::to_ros`]; the other Twist components are ignored (a walking robot
    /// cannot follow them).
    pub fn from_ros(t: &Twist) -> Self {
        let mut c = <Self as crate::Message>::zeroed();
        c.vx = t.linear.x as f32;
        c.vy = t.linear.y as f32;
        c.yaw_rate = t.angular.z as f32;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_roundtrip() {
        let mut c = <VelocityCommand as crate::Message>::zeroed();
        c.vx = 0.5;
        c.vy = -0.1;
        c.yaw_rate = 0.25;
        let t = c.to_ros();
        assert_eq!((t.linear.x, t.angular.z), (0.5, 0.25));
        assert_eq!(VelocityCommand::from_ros(&t), c);
    }
}
