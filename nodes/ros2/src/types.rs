//! The ROS 2 message types daji reads and writes, by name: for `daji echo --ros` and for the
//! recorder's ROS 2 topics. A message of these types decodes into daji's own structs (field
//! order = IDL order) and re-encodes to the same CDR.

use daji_msgs::ros::{
    BoolMsg, DiagnosticArray, ExecutedIntentMsg, Imu, IntentChunkMsg, JointState, RosMessage,
    StringMsg, TfMessage, Twist,
};
use daji_msgs::unitree::{LowCmd, LowState};

/// The ROS type of each of the bridge's default topics.
pub const DEFAULT_TYPES: &[(&str, &str)] = &[
    ("/daji/instruction", StringMsg::ROS_TYPE),
    ("/daji/estop", BoolMsg::ROS_TYPE),
    ("/cmd_vel", Twist::ROS_TYPE),
    ("/joint_states", JointState::ROS_TYPE),
    ("/daji/joint_command", JointState::ROS_TYPE),
    ("/imu", Imu::ROS_TYPE),
    ("/lowcmd", LowCmd::ROS_TYPE),
    ("/lowstate", LowState::ROS_TYPE),
    ("/diagnostics", DiagnosticArray::ROS_TYPE),
    ("/daji/intent", IntentChunkMsg::ROS_TYPE),
    ("/daji/executed_intent", ExecutedIntentMsg::ROS_TYPE),
    ("/robot_description", StringMsg::ROS_TYPE),
    ("/tf", TfMessage::ROS_TYPE),
    ("/tf_static", TfMessage::ROS_TYPE),
    ("/daji/instruction_status", StringMsg::ROS_TYPE),
];

/// Topics sent once and kept for late joiners (transient local), as ROS 2 does.
pub fn is_latched(topic: &str) -> bool {
    matches!(topic, "/robot_description" | "/tf_static")
}

/// Every type name daji knows, sorted.
pub fn known_types() -> Vec<&'static str> {
    let mut v: Vec<&str> = DEFAULT_TYPES.iter().map(|(_, t)| *t).collect();
    v.sort();
    v.dedup();
    v
}

/// `TOPIC` or `TOPIC:pkg/msg/Type` → (topic, type), the type defaulting from the bridge's
/// topic names.
pub fn parse_topic(spec: &str) -> Result<(String, &'static str), String> {
    let (topic, ty) = match spec.split_once(':') {
        Some((t, ty)) => (t, Some(ty)),
        None => (spec, None),
    };
    if !topic.starts_with('/') {
        return Err(format!("ROS topic {topic:?} must start with '/'"));
    }
    let ty = match ty {
        Some(ty) => known_types().into_iter().find(|k| *k == ty).ok_or_else(|| {
            format!("unknown ROS type {ty:?}; expected one of: {}", known_types().join(", "))
        })?,
        None => DEFAULT_TYPES
            .iter()
            .find(|(t, _)| *t == topic)
            .map(|(_, ty)| *ty)
            .ok_or_else(|| {
                format!(
                    "no known type for ROS topic {topic:?}; write it as {topic}:pkg/msg/Type (one of: {})",
                    known_types().join(", ")
                )
            })?,
    };
    Ok((topic.to_string(), ty))
}

/// Something to do with a ROS type known only by name.
pub trait TypeVisitor {
    type Out;
    fn visit<M: RosMessage + std::fmt::Debug + 'static>(self) -> Self::Out;
}

/// Calls `v.visit::<M>()` for the type named `ty`; `None` for a type daji does not know.
pub fn with_type<V: TypeVisitor>(ty: &str, v: V) -> Option<V::Out> {
    Some(match ty {
        t if t == StringMsg::ROS_TYPE => v.visit::<StringMsg>(),
        t if t == BoolMsg::ROS_TYPE => v.visit::<BoolMsg>(),
        t if t == Twist::ROS_TYPE => v.visit::<Twist>(),
        t if t == JointState::ROS_TYPE => v.visit::<JointState>(),
        t if t == Imu::ROS_TYPE => v.visit::<Imu>(),
        t if t == LowCmd::ROS_TYPE => v.visit::<LowCmd>(),
        t if t == LowState::ROS_TYPE => v.visit::<LowState>(),
        t if t == DiagnosticArray::ROS_TYPE => v.visit::<DiagnosticArray>(),
        t if t == IntentChunkMsg::ROS_TYPE => v.visit::<IntentChunkMsg>(),
        t if t == ExecutedIntentMsg::ROS_TYPE => v.visit::<ExecutedIntentMsg>(),
        t if t == TfMessage::ROS_TYPE => v.visit::<TfMessage>(),
        _ => return None,
    })
}

/// The `ros2msg` definition of a known type.
pub fn definition(ty: &str) -> Option<&'static str> {
    struct Def;
    impl TypeVisitor for Def {
        type Out = &'static str;
        fn visit<M: RosMessage + std::fmt::Debug + 'static>(self) -> &'static str {
            M::DEFINITION
        }
    }
    with_type(ty, Def)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_resolve_to_types() {
        assert_eq!(
            parse_topic("/joint_states").unwrap().1,
            "sensor_msgs/msg/JointState"
        );
        assert_eq!(
            parse_topic("/my/cmd:geometry_msgs/msg/Twist").unwrap(),
            ("/my/cmd".to_string(), "geometry_msgs/msg/Twist")
        );
        assert!(parse_topic("/unknown")
            .unwrap_err()
            .contains("pkg/msg/Type"));
        assert!(parse_topic("/x:foo/msg/Bar")
            .unwrap_err()
            .contains("unknown ROS type"));
        assert!(parse_topic("joint_states").is_err());
        assert!(definition("std_msgs/msg/String")
            .unwrap()
            .contains("string data"));
    }
}
