//! `daji echo --ros TOPIC`: prints a ROS 2 topic as JSON lines, for people without a ROS 2
//! installation. The type comes from the bridge's default topic names or `--type`.

use std::process::ExitCode;
use std::time::Duration;

use daji_msgs::ros::RosMessage;
use daji_ros2::{dds, types};
use futures::StreamExt;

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
    let spec = match a.ros_type {
        Some(t) => format!("{}:{t}", a.topic),
        None => a.topic.to_string(),
    };
    let ty = match types::parse_topic(&spec) {
        Ok((_, ty)) => ty,
        Err(e) => {
            eprintln!("daji: error: {e}");
            return ExitCode::from(2);
        }
    };
    struct Echo<'a>(&'a Args<'a>);
    impl types::TypeVisitor for Echo<'_> {
        type Out = anyhow::Result<u64>;
        fn visit<M: RosMessage + std::fmt::Debug + 'static>(self) -> anyhow::Result<u64> {
            echo::<M>(self.0)
        }
    }
    let r = types::with_type(ty, Echo(&a)).expect("parse_topic returns known types");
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
