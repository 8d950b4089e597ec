//! `daji echo TOPIC`: prints the messages of one of the graph's iceoryx2 topics.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use daji_msgs::{
    EStop, ExecutedIntent, Instruction, IntentChunk, JointCommand, Message, NodeStatus, RobotState,
    VelocityCommand,
};
use daji_runtime::transport::{topics, Transport, TransportError};

/// One line describing a message.
trait Describe: Message {
    fn describe(&self) -> String;
}

impl Describe for RobotState {
    fn describe(&self) -> String {
        format!(
            "seq {} tick {} t {:.3} s q[0..3] {:?} imu quat {:?}{}",
            self.header.seq,
            self.tick,
            self.robot_time_ns as f64 / 1e9,
            &self.joints.q[..3],
            self.imu.quat_wxyz,
            // The simulator's ground truth: how high the pelvis is (is the robot up?).
            if self.privileged.valid == 1 {
                format!(" pelvis z {:.3} m", self.privileged.base_pos[2])
            } else {
                String::new()
            }
        )
    }
}
impl Describe for JointCommand {
    fn describe(&self) -> String {
        let m = &self.motors[0];
        format!(
            "seq {} mode {:?} state_tick {} motor0 q {} dq {} kp {} kd {} tau {}",
            self.header.seq,
            self.mode(),
            self.state_tick,
            m.q,
            m.dq,
            m.kp,
            m.kd,
            m.tau
        )
    }
}
impl Describe for IntentChunk {
    fn describe(&self) -> String {
        format!(
            "seq {} chunk {} instruction {} first frame {} latents[0][0..4] {:?}",
            self.header.seq,
            self.chunk_index,
            self.instruction_id,
            self.first_frame_ns,
            &self.latents[0][..4]
        )
    }
}
impl Describe for ExecutedIntent {
    fn describe(&self) -> String {
        format!(
            "seq {} tick {} t {:.2} s chunk {} frame {} source {} z[0..4] {:?}",
            self.header.seq,
            self.tick,
            self.robot_time_ns as f64 / 1e9,
            self.chunk_index,
            self.frame,
            self.source,
            &self.latent[..4]
        )
    }
}
impl Describe for Instruction {
    fn describe(&self) -> String {
        format!(
            "seq {} id {} {:?}",
            self.header.seq,
            self.id,
            self.text().unwrap_or("<invalid>")
        )
    }
}
impl Describe for EStop {
    fn describe(&self) -> String {
        format!(
            "seq {} engaged {} source {}",
            self.header.seq, self.engaged, self.source
        )
    }
}
impl Describe for daji_msgs::InstructionStatus {
    fn describe(&self) -> String {
        format!(
            "seq {} instruction {} {:?}: {}",
            self.header.seq,
            self.instruction_id,
            self.text(),
            daji_msgs::InstructionStatus::describe(self)
        )
    }
}
impl Describe for VelocityCommand {
    fn describe(&self) -> String {
        format!(
            "seq {} vx {} vy {} yaw rate {}",
            self.header.seq, self.vx, self.vy, self.yaw_rate
        )
    }
}
impl Describe for NodeStatus {
    fn describe(&self) -> String {
        format!(
            "{} ({}) pid {} {} cycles {} misses {}",
            self.name(),
            self.kind(),
            self.pid,
            self.health().map_or("invalid", |h| h.as_str()),
            self.cycles,
            self.deadline_misses
        )
    }
}

fn echo<T: Describe>(
    t: &Transport,
    topic: &str,
    count: Option<u64>,
    timeout: Option<f64>,
) -> Result<u64, TransportError> {
    let sub = t.observer::<T>(topic)?;
    let start = Instant::now();
    let mut n = 0;
    while daji_runtime::signal::requested().is_none() {
        if timeout.is_some_and(|s| start.elapsed() >= Duration::from_secs_f64(s))
            || count.is_some_and(|c| n >= c)
        {
            break;
        }
        sub.wait(Duration::from_millis(100));
        while let Some(m) = sub.receive()? {
            println!("{}", m.describe());
            n += 1;
            if count.is_some_and(|c| n >= c) {
                break;
            }
        }
    }
    Ok(n)
}

pub fn run(graph: &str, topic: &str, count: Option<u64>, timeout: Option<f64>) -> ExitCode {
    daji_runtime::signal::install();
    let t = match Transport::new(graph, &format!("daji-echo-{}", std::process::id())) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("daji: error: {e}");
            return ExitCode::from(2);
        }
    };
    let r = match topic {
        topics::ROBOT_STATE => echo::<RobotState>(&t, topic, count, timeout),
        topics::JOINT_COMMAND => echo::<JointCommand>(&t, topic, count, timeout),
        topics::INTENT_CHUNK => echo::<IntentChunk>(&t, topic, count, timeout),
        topics::EXECUTED_INTENT => echo::<ExecutedIntent>(&t, topic, count, timeout),
        topics::INSTRUCTION => echo::<Instruction>(&t, topic, count, timeout),
        topics::DIAGNOSTICS => echo::<NodeStatus>(&t, topic, count, timeout),
        topics::VELOCITY_COMMAND => echo::<VelocityCommand>(&t, topic, count, timeout),
        topics::ESTOP => echo::<EStop>(&t, topic, count, timeout),
        topics::INSTRUCTION_STATUS => {
            echo::<daji_msgs::InstructionStatus>(&t, topic, count, timeout)
        }
        other => {
            eprintln!(
                "daji: error: unknown topic {other:?}; expected one of: {}",
                [
                    topics::ROBOT_STATE,
                    topics::JOINT_COMMAND,
                    topics::INTENT_CHUNK,
                    topics::EXECUTED_INTENT,
                    topics::INSTRUCTION,
                    topics::INSTRUCTION_STATUS,
                    topics::DIAGNOSTICS,
                    topics::VELOCITY_COMMAND,
                    topics::ESTOP
                ]
                .join(", ")
            );
            return ExitCode::from(2);
        }
    };
    match r {
        Ok(n) if count.is_some_and(|c| n < c) => {
            eprintln!("daji: received {n} of {} messages", count.unwrap());
            ExitCode::FAILURE
        }
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("daji: error: {e}");
            ExitCode::FAILURE
        }
    }
}

// `daji echo`'s arguments (its help text is the variant's doc comment in main.rs).
#[derive(clap::Args)]
pub struct EchoArgs {
    /// An iceoryx2 topic, or with --ros a ROS 2 topic (`/joint_states`, `/lowcmd`, …).
    pub topic: String,
    /// Graph name.
    #[arg(long, default_value = "demo")]
    pub graph: String,
    /// Read the topic from ROS 2 (prints JSON lines).
    #[arg(long)]
    pub ros: bool,
    /// ROS 2 type (`sensor_msgs/msg/JointState`); default: from the bridge's topic names.
    #[arg(long = "type", requires = "ros")]
    pub ros_type: Option<String>,
    /// Network for DDS: lo (default), an interface name, an IP address, or all.
    #[arg(long, default_value = "lo")]
    pub interface: String,
    /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Stop after this many messages (exit 1 if fewer arrive before --timeout).
    #[arg(long)]
    pub count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub timeout: Option<f64>,
}

/// `daji echo`: an iceoryx2 topic of a running graph, or with `--ros` a ROS 2 topic.
pub fn run_cli(a: EchoArgs) -> ExitCode {
    if a.ros {
        crate::echo_ros::run(crate::echo_ros::Args {
            topic: &a.topic,
            ros_type: a.ros_type.as_deref(),
            interface: &a.interface,
            domain_id: a.domain_id,
            count: a.count,
            timeout: a.timeout,
        })
    } else {
        run(&a.graph, &a.topic, a.count, a.timeout)
    }
}
