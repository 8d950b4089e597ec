//! `daji say`: an instruction for DAJI-Flow, on a graph's iceoryx2 `instruction` topic or on
//! ROS 2 `/daji/instruction`, checked by the rules Flow applies before it is sent; then what
//! Flow made of it (`instruction_status`): understood as which behaviour, or not understood
//! (exit 3), and from which robot frame it took effect.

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
    /// Seconds to wait for DAJI-Flow's answer (0: send and leave).
    #[arg(long, default_value_t = 5.0)]
    pub status_s: f64,
}

/// What Flow answered: its status lines, and whether it refused the instruction.
struct Answer {
    lines: Vec<String>,
    rejected: bool,
}

impl Answer {
    fn none(wait: f64) -> Self {
        Self {
            lines: vec![format!(
                "no answer from DAJI-Flow within {wait} s (a graph without a flow node, or an older one)"
            )],
            rejected: false,
        }
    }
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
        say_ros(
            &text,
            &a.topic,
            &a.interface,
            a.domain_id,
            a.wait_s,
            a.status_s,
        )
        .map(|(d, ans)| {
            (
                format!("instruction sent on {} (ROS 2 domain {d})", a.topic),
                ans,
            )
        })
    } else {
        let graph = a.graph.unwrap_or_default();
        say(&text, &graph, a.repeat_for, a.status_s)
            .map(|(id, ans)| (format!("instruction {id} sent to graph {graph}"), ans))
    };
    match sent {
        Ok((line, answer)) => {
            println!("{line}");
            let Some(answer) = answer else {
                return ExitCode::SUCCESS;
            };
            for l in &answer.lines {
                println!("{l}");
            }
            if answer.rejected {
                ExitCode::from(3)
            } else {
                ExitCode::SUCCESS
            }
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

/// Collects Flow's statuses of one instruction until it is in effect or refused.
#[derive(Default)]
struct Listening {
    lines: Vec<String>,
    rejected: bool,
    done: bool,
}

impl Listening {
    fn hear(&mut self, st: &daji_msgs::InstructionStatus) {
        use daji_msgs::InstructionState;
        self.lines.push(st.describe());
        match st.state() {
            Some(InstructionState::Rejected) => {
                self.rejected = true;
                self.done = true;
            }
            Some(InstructionState::InEffect) => self.done = true,
            _ => {}
        }
    }

    fn answer(self, wait: f64) -> Answer {
        if self.lines.is_empty() {
            Answer::none(wait)
        } else {
            Answer {
                lines: self.lines,
                rejected: self.rejected,
            }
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
/// applies), then waits up to `status_s` for Flow's statuses of it.
fn say(
    text: &str,
    graph: &str,
    repeat_for: f64,
    status_s: f64,
) -> Result<(u64, Option<Answer>), SayError> {
    use daji_runtime::transport::topics;
    use std::time::{Duration, Instant};
    let id = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let msg = daji_msgs::Instruction::new(id, text, 0, 0).map_err(SayError::Refused)?;
    let run = || -> anyhow::Result<Option<Answer>> {
        let t = crate::send_cmd::join_running(graph, topics::INSTRUCTION)?;
        // Subscribed before the instruction goes out: no status can be missed.
        let statuses = (status_s > 0.0)
            .then(|| t.subscriber::<daji_msgs::InstructionStatus>(topics::INSTRUCTION_STATUS))
            .transpose()?;
        let p = t.publisher::<daji_msgs::Instruction>(topics::INSTRUCTION)?;
        let start = Instant::now();
        let resend_until = start + Duration::from_secs_f64(repeat_for.max(0.0));
        let deadline = start + Duration::from_secs_f64(repeat_for.max(0.0) + status_s.max(0.0));
        let mut next_send = start;
        let mut heard = Listening::default();
        loop {
            let now = Instant::now();
            if now >= next_send
                && (now <= resend_until || next_send == start)
                && heard.lines.is_empty()
            {
                p.publish(&msg)?;
                next_send = now + Duration::from_millis(100);
            }
            let Some(s) = &statuses else {
                if now >= resend_until {
                    crate::send_cmd::linger();
                    return Ok(None);
                }
                std::thread::sleep(Duration::from_millis(100));
                continue;
            };
            s.wait(Duration::from_millis(50));
            while let Some(st) = s.receive()? {
                if st.instruction_id == id {
                    heard.hear(&st);
                }
            }
            if heard.done || Instant::now() >= deadline {
                return Ok(Some(heard.answer(status_s)));
            }
        }
    };
    let answer = run().map_err(SayError::Failed)?;
    Ok((id, answer))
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
    status_s: f64,
) -> Result<(u16, Option<Answer>), SayError> {
    use daji_ros2::dds;
    daji_msgs::Instruction::new(0, text, 0, 0).map_err(SayError::Refused)?;
    let run = || -> anyhow::Result<(u16, Option<Answer>)> {
        let net = dds::Network::resolve(interface).map_err(|m| anyhow::anyhow!("{m}"))?;
        let domain = match domain_id {
            Some(d) => d,
            None => dds::env_domain_id().map_err(|m| anyhow::anyhow!("{m}"))?,
        };
        let ctx = dds::context(domain, &net)?;
        let mut node = dds::node(&ctx, &format!("say_{}", std::process::id()))?;
        let publisher =
            dds::publisher::<daji_msgs::ros::StringMsg>(&mut node, topic, &dds::qos(true, 10))?;
        // Flow's answers, matched by text (the bridge gives the instruction its id).
        let statuses = dds::subscription::<daji_msgs::ros::StringMsg>(
            &mut node,
            "/daji/instruction_status",
            &dds::qos(true, 10),
        )?;
        let (spinner, rt) = dds::spinner_runtime(&mut node)?;
        let msg = daji_msgs::ros::StringMsg {
            data: text.trim().to_string(),
        };
        let want = msg.data.clone();
        let answer = rt.block_on(async {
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
                    if status_s <= 0.0 {
                        // Reliable delivery: let the acknowledgement come back before leaving.
                        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
                        return Ok(None);
                    }
                    Ok(Some(ros_answer(&statuses, &want, status_s).await))
                } => r,
            }
        });
        Ok((domain, answer?))
    };
    run().map_err(SayError::Failed)
}

/// Flow's statuses for the instruction `text` from `/daji/instruction_status` (JSON), until it
/// is in effect or refused, or `status_s` passed.
async fn ros_answer(
    statuses: &ros2_client::Subscription<daji_msgs::ros::StringMsg>,
    text: &str,
    status_s: f64,
) -> Answer {
    use futures::StreamExt;
    let mut heard = Listening::default();
    let stream = statuses.async_stream();
    futures::pin_mut!(stream);
    let _ = tokio::time::timeout(std::time::Duration::from_secs_f64(status_s), async {
        while let Some(Ok((m, _))) = stream.next().await {
            let Ok(j) = serde_json::from_str::<serde_json::Value>(&m.data) else {
                continue;
            };
            if j["text"] != text {
                continue;
            }
            heard.hear(&status_from_json(&j));
            if heard.done {
                return;
            }
        }
    })
    .await;
    heard.answer(status_s)
}

/// The status a `/daji/instruction_status` JSON message describes.
fn status_from_json(j: &serde_json::Value) -> daji_msgs::InstructionStatus {
    use daji_msgs::InstructionState;
    let state = match j["status"].as_str() {
        Some("rejected") => InstructionState::Rejected,
        Some("in effect") => InstructionState::InEffect,
        _ => InstructionState::Accepted,
    };
    let num = |k: &str| j[k].as_f64().map(|v| v as f32);
    let mut st = daji_msgs::InstructionStatus::new(
        j["id"].as_u64().unwrap_or(0),
        j["text"].as_str().unwrap_or(""),
        state,
        j["behaviour"].as_str().unwrap_or(""),
        num("confidence"),
        num("threshold"),
        j["reason"].as_str().unwrap_or(""),
        j["stamp_ns"].as_u64().unwrap_or(0),
    );
    st.took_effect_robot_ns = (j["robot_time_s"].as_f64().unwrap_or(0.0) * 1e9) as u64;
    st.after_ns = (j["after_ms"].as_f64().unwrap_or(0.0) * 1e6) as u64;
    st
}
