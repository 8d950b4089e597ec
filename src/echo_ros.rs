//! `daji echo --ros TOPIC`: prints a ROS 2 topic as JSON lines, for people without a ROS 2
//! installation. The type comes from the bridge's default topic names or `--type`.

use std::process::ExitCode;
use std::time::Duration;

use daji_msgs::ros::{
    BoolMsg, DiagnosticArray, ExecutedIntentMsg, Imu, IntentChunkMsg, JointState, RosMessage,
    StringMsg, Twist,
};
use daji_msgs::unitree::{LowCmd, LowState};
use daji_nodes::ros2::dds;
use futures::StreamExt;

/// The ROS type of each of the bridge's default topics.
const DEFAULT_TYPES: &[(&str, &str)] = &[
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
];

pub struct Args<'a> {
    pub topic: &'a str,
    pub ros_type: Option<&'a str>,
    pub interface: &'a str,
    pub domain_id: Option<u16>,
    pub count: Option<u64>,
    pub timeout: Option<f64>,
}

pub fn run(a: Args) -> ExitCode {
    daji_runtime::signal::install();
    let ty = a.ros_type.map(str::to_string).or_else(|| {
        DEFAULT_TYPES
            .iter()
            .find(|(t, _)| *t == a.topic)
            .map(|(_, ty)| ty.to_string())
    });
    let Some(ty) = ty else {
        eprintln!(
            "daji: error: no known type for ROS topic {:?}; give --type (one of: {})",
            a.topic,
            types().join(", ")
        );
        return ExitCode::from(2);
    };
    let r = match ty.as_str() {
        t if t == StringMsg::ROS_TYPE => echo::<StringMsg>(&a),
        t if t == BoolMsg::ROS_TYPE => echo::<BoolMsg>(&a),
        t if t == Twist::ROS_TYPE => echo::<Twist>(&a),
        t if t == JointState::ROS_TYPE => echo::<JointState>(&a),
        t if t == Imu::ROS_TYPE => echo::<Imu>(&a),
        t if t == LowCmd::ROS_TYPE => echo::<LowCmd>(&a),
        t if t == LowState::ROS_TYPE => echo::<LowState>(&a),
        t if t == DiagnosticArray::ROS_TYPE => echo::<DiagnosticArray>(&a),
        t if t == IntentChunkMsg::ROS_TYPE => echo::<IntentChunkMsg>(&a),
        t if t == ExecutedIntentMsg::ROS_TYPE => echo::<ExecutedIntentMsg>(&a),
        other => {
            eprintln!(
                "daji: error: unknown ROS type {other:?}; expected one of: {}",
                types().join(", ")
            );
            return ExitCode::from(2);
        }
    };
    match r {
        Ok(n) if a.count.is_some_and(|c| n < c) => {
            eprintln!("daji: received {n} of {} messages", a.count.unwrap());
            ExitCode::FAILURE
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn types() -> Vec<&'static str> {
    let mut v: Vec<&str> = DEFAULT_TYPES.iter().map(|(_, t)| *t).collect();
    v.sort();
    v.dedup();
    v
}

fn echo<M>(a: &Args) -> anyhow::Result<u64>
where
    M: RosMessage + 'static,
{
    let net = dds::Network::resolve(a.interface).map_err(|m| anyhow::anyhow!("{m}"))?;
    let domain = match a.domain_id {
        Some(d) => d,
        None => dds::env_domain_id().map_err(|m| anyhow::anyhow!("{m}"))?,
    };
    let ctx = dds::context(domain, &net)?;
    let mut node = dds::node(&ctx, &format!("echo_{}", std::process::id()))?;
    // Best-effort matches reliable and best-effort writers alike.
    let sub = dds::subscription::<M>(&mut node, a.topic, &dds::qos(false, 10))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()?;
    let limit = a.timeout.map(Duration::from_secs_f64);
    let mut n = 0u64;
    rt.block_on(async {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        let deadline = limit.map(|l| tokio::time::Instant::now() + l);
        while a.count.is_none_or(|c| n < c) && daji_runtime::signal::requested().is_none() {
            let next = tokio::time::timeout(Duration::from_millis(100), stream.next());
            match next.await {
                Ok(Some(Ok((m, _)))) => {
                    n += 1;
                    println!("{}", serde_json::to_string(&m).unwrap_or_default());
                }
                Ok(Some(Err(e))) => {
                    eprintln!("daji: dropped a message that does not decode: {e:?}")
                }
                Ok(None) => break,
                Err(_) => {}
            }
            if deadline.is_some_and(|d| tokio::time::Instant::now() >= d) {
                break;
            }
        }
    });
    Ok(n)
}
