//! `daji say`: an instruction for DAJI-Flow, on a graph's iceoryx2 `instruction` topic or on
//! ROS 2 `/daji/instruction`, checked by the rules Flow applies before it is sent.

use std::process::ExitCode;

// `daji say`'s arguments (its help text is the variant's doc comment in main.rs).
#[derive(clap::Args)]
pub struct SayArgs {
    /// The instruction; `-` reads it from standard input.
    pub text: String,
    /// Publish on this graph's iceoryx2 `instruction` topic (same host).
    #[arg(long, required_unless_present = "ros", conflicts_with = "ros")]
    pub graph: Option<String>,
    /// Keep re-sending for this long, s (a Flow node that starts later still gets it).
    #[arg(long, default_value_t = 0.3)]
    pub repeat_for: f64,
    /// Publish a std_msgs/String on ROS 2 instead (any host that reaches the bridge).
    #[arg(long)]
    pub ros: bool,
    /// ROS 2 topic.
    #[arg(long, default_value = "/daji/instruction")]
    pub topic: String,
    /// Network for DDS: lo (default), an interface name, an IP address, or all.
    #[arg(long, default_value = "lo")]
    pub interface: String,
    /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// Seconds to wait for a subscriber (the bridge) to match.
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
}

pub fn run(a: SayArgs) -> ExitCode {
    let text = match read_text(&a.text) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("daji say: error: {e}");
            return ExitCode::from(2);
        }
    };
    let sent = if a.ros {
        say_ros(&text, &a.topic, &a.interface, a.domain_id, a.wait_s)
            .map(|d| format!("instruction sent on {} (ROS 2 domain {d})", a.topic))
    } else {
        let graph = a.graph.unwrap_or_default();
        say(&text, &graph, a.repeat_for).map(|id| format!("instruction {id} sent to graph {graph}"))
    };
    match sent {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(SayError::Refused(e)) => {
            eprintln!("daji say: error: {e}");
            ExitCode::from(2)
        }
        Err(SayError::Failed(e)) => {
            eprintln!("daji say: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// The text argument of `daji say`; `-` reads standard input (which must be UTF-8).
fn read_text(text: &str) -> anyhow::Result<String> {
    if text == "-" {
        let mut buf = Vec::new();
        std::io::Read::read_to_end(&mut std::io::stdin(), &mut buf)?;
        String::from_utf8(buf)
            .map_err(|_| anyhow::anyhow!("{}", daji_msgs::InstructionError::InvalidUtf8))
    } else {
        Ok(text.to_string())
    }
}

/// `daji say TEXT --graph G`: publishes an `Instruction` (validated here: the same rules Flow
/// applies).
fn say(text: &str, graph: &str, repeat_for: f64) -> Result<u64, SayError> {
    let id = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let msg = daji_msgs::Instruction::new(id, text, 0, 0).map_err(SayError::Refused)?;
    crate::send_cmd::publish_repeated(
        graph,
        daji_runtime::transport::topics::INSTRUCTION,
        &msg,
        repeat_for,
        std::time::Duration::from_millis(100),
    )
    .map_err(SayError::Failed)?;
    Ok(id)
}

enum SayError {
    /// The text breaks the instruction rule (exit 2).
    Refused(daji_msgs::InstructionError),
    /// No DDS, or no subscriber matched (exit 1).
    Failed(anyhow::Error),
}

/// `daji say TEXT --ros`: one `std_msgs/String` on `topic`, once a subscriber (the bridge)
/// has matched, for people without a ROS 2 installation. Returns the domain used.
fn say_ros(
    text: &str,
    topic: &str,
    interface: &str,
    domain_id: Option<u16>,
    wait_s: f64,
) -> Result<u16, SayError> {
    use daji_ros2::dds;
    daji_msgs::Instruction::new(0, text, 0, 0).map_err(SayError::Refused)?;
    let run = || -> anyhow::Result<u16> {
        let net = dds::Network::resolve(interface).map_err(|m| anyhow::anyhow!("{m}"))?;
        let domain = match domain_id {
            Some(d) => d,
            None => dds::env_domain_id().map_err(|m| anyhow::anyhow!("{m}"))?,
        };
        let ctx = dds::context(domain, &net)?;
        let mut node = dds::node(&ctx, &format!("say_{}", std::process::id()))?;
        let publisher =
            dds::publisher::<daji_msgs::ros::StringMsg>(&mut node, topic, &dds::qos(true, 10))?;
        let (spinner, rt) = dds::spinner_runtime(&mut node)?;
        let msg = daji_msgs::ros::StringMsg {
            data: text.trim().to_string(),
        };
        rt.block_on(async {
            tokio::select! {
                _ = spinner.spin() => anyhow::bail!("ROS 2 spinner stopped"),
                r = async {
                    tokio::time::timeout(
                        std::time::Duration::from_secs_f64(wait_s.max(0.0)),
                        publisher.wait_for_subscription(&node),
                    )
                    .await
                    .map_err(|_| anyhow::anyhow!("no subscriber on {topic} within {wait_s} s (is the ros2 bridge running, on this domain and network?)"))?;
                    // Discovery is two-sided: the subscriber may not know this writer yet when
                    // its reader shows up here, and a volatile sample sent before that is lost.
                    tokio::time::sleep(std::time::Duration::from_millis(250)).await;
                    publisher.publish(msg).map_err(|e| anyhow::anyhow!("publish: {e}"))?;
                    // Reliable delivery: let the acknowledgement come back before leaving.
                    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
                    Ok(())
                } => r,
            }
        })?;
        Ok(domain)
    };
    run().map_err(SayError::Failed)
}
