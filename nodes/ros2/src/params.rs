//! The bridge's parameters: which topics cross, their ROS 2 names, the network and domain.

use serde::Deserialize;

use crate::dds::{self, Network};
use crate::hardware::HardwareParams;

/// Which way intent chunks cross ROS 2 (Flow and Act on two hosts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntentBridge {
    /// Intents stay on iceoryx2 (Flow and Act on this host).
    Off,
    /// This host runs Flow: chunks out, executed intents in.
    Send,
    /// This host runs Act: chunks in, executed intents out.
    Receive,
}

/// ROS 2 topic names; an empty name switches that topic off.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Topics {
    pub instruction: String,
    pub estop: String,
    pub cmd_vel: String,
    pub joint_states: String,
    pub imu: String,
    pub joint_command: String,
    pub lowcmd: String,
    pub diagnostics: String,
    pub intent: String,
    pub executed_intent: String,
    pub lowstate: String,
    /// The URDF (transient local, as `robot_state_publisher` sends it).
    pub robot_description: String,
    /// Link transforms from each state (at `state_rate_hz`).
    pub tf: String,
    /// The URDF's fixed joints, once (transient local).
    pub tf_static: String,
    /// What Flow made of each instruction (JSON in `std_msgs/String`).
    pub instruction_status: String,
}

impl Default for Ros2Topics {
    fn default() -> Self {
        Self {
            instruction: "/daji/instruction".into(),
            estop: "/daji/estop".into(),
            cmd_vel: "/cmd_vel".into(),
            joint_states: "/joint_states".into(),
            imu: "/imu".into(),
            joint_command: "/daji/joint_command".into(),
            lowcmd: "/lowcmd".into(),
            diagnostics: "/diagnostics".into(),
            intent: "/daji/intent".into(),
            executed_intent: "/daji/executed_intent".into(),
            lowstate: "/lowstate".into(),
            robot_description: "/robot_description".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
            instruction_status: "/daji/instruction_status".into(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2Params {
    /// DDS domain; unset: `$ROS_DOMAIN_ID`, else 0.
    pub domain_id: Option<u16>,
    /// "lo" (default: nothing leaves the machine), an interface name, an IP address, or "all".
    pub interface: String,
    pub topics: Ros2Topics,
    /// Most `/joint_states` + `/imu` per second of robot time; 0 = every state.
    pub state_rate_hz: f64,
    /// `/diagnostics` per second.
    pub diagnostics_rate_hz: f64,
    /// Reliability of `/joint_states`, `/imu`: sensor data is best-effort by ROS convention.
    pub sensor_reliable: bool,
    /// Reliability of commands, instructions and intents.
    pub command_reliable: bool,
    /// Keep-last depth of every topic.
    pub depth: usize,
    pub intent: IntentBridge,
    /// `LowCmd.mode_machine` in simulation (hardware mode echoes the robot's).
    pub mode_machine: u8,
    /// Hardware mode: `/lowstate` replaces the simulator as the source of `RobotState`.
    pub hardware: Option<HardwareParams>,
    /// The robot's URDF for `/robot_description`, `/tf` and `/tf_static` (relative to the
    /// graph file; "" leaves the three out).
    pub urdf: String,
}

impl Default for Ros2Params {
    fn default() -> Self {
        Self {
            domain_id: None,
            interface: "lo".into(),
            topics: Ros2Topics::default(),
            state_rate_hz: 50.0,
            diagnostics_rate_hz: 1.0,
            sensor_reliable: false,
            command_reliable: true,
            depth: 10,
            intent: IntentBridge::Off,
            mode_machine: 0,
            hardware: None,
            urdf: daji_msgs::assets::g1_urdf().to_string_lossy().into_owned(),
        }
    }
}

impl Ros2Params {
    pub fn check(&self) -> Result<(), (String, String)> {
        if let Some(d) = self.domain_id {
            if d > 232 {
                return Err(("domain_id".into(), format!("expected 0..=232, found {d}")));
            }
        } else {
            dds::env_domain_id().map_err(|m| ("domain_id".into(), m))?;
        }
        Network::resolve(&self.interface).map_err(|m| ("interface".into(), m))?;
        for (k, v) in [
            ("state_rate_hz", self.state_rate_hz),
            ("diagnostics_rate_hz", self.diagnostics_rate_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((k.into(), format!("expected Hz ≥ 0, found {v}")));
            }
        }
        if !(1..=1000).contains(&self.depth) {
            return Err((
                "depth".into(),
                format!("expected 1..=1000, found {}", self.depth),
            ));
        }
        if let Some(h) = &self.hardware {
            h.check().map_err(|(k, m)| (format!("hardware.{k}"), m))?;
            if self.topics.lowstate.is_empty() || self.topics.lowcmd.is_empty() {
                return Err((
                    "topics".into(),
                    "hardware mode needs topics.lowstate and topics.lowcmd".into(),
                ));
            }
        }
        Ok(())
    }

    pub fn domain(&self) -> u16 {
        self.domain_id
            .unwrap_or_else(|| dds::env_domain_id().unwrap_or(0))
    }
}
