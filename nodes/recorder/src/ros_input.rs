//! The ROS 2 side of the recorder: a thread that subscribes to chosen DDS topics and hands
//! every message, re-encoded to CDR, to the recorder.

use std::time::Duration;

use crate::bag::{self};

/// Starts the thread that subscribes to `topics` (channel, ROS topic, type) on DDS and sends
/// every message, re-encoded to CDR, to the recorder.
pub(crate) fn ros_thread(
    topics: Vec<(usize, &'static str, &'static str)>,
    interface: &str,
    domain: Option<u16>,
) -> anyhow::Result<std::sync::mpsc::Receiver<(usize, u64, Vec<u8>)>> {
    use daji_ros2::{dds, types};
    use futures::StreamExt;
    use std::future::Future;
    use std::pin::Pin;
    type Task = Pin<Box<dyn Future<Output = ()>>>;
    type Tx = std::sync::mpsc::Sender<(usize, u64, Vec<u8>)>;
    struct Sub<'a> {
        node: &'a mut ros2_client::Node,
        topic: &'static str,
        channel: usize,
        tx: Tx,
    }
    impl types::TypeVisitor for Sub<'_> {
        type Out = anyhow::Result<Task>;
        fn visit<M: daji_msgs::ros::RosMessage + std::fmt::Debug + 'static>(
            self,
        ) -> anyhow::Result<Task> {
            // Best-effort matches reliable and best-effort writers alike; a latched topic needs
            // a transient-local reader to get what was sent before it joined.
            let qos = if types::is_latched(self.topic) {
                dds::latched_qos()
            } else {
                dds::qos(false, 100)
            };
            let sub = dds::subscription::<M>(self.node, self.topic, &qos)?;
            let (tx, channel) = (self.tx, self.channel);
            Ok(Box::pin(async move {
                let stream = sub.async_stream();
                futures::pin_mut!(stream);
                while let Some(r) = stream.next().await {
                    if let Ok((m, _)) = r {
                        if tx
                            .send((channel, daji_msgs::now_ns(), bag::to_cdr(&m)))
                            .is_err()
                        {
                            return;
                        }
                    }
                }
            }))
        }
    }
    let net =
        dds::Network::resolve(interface).map_err(|m| anyhow::anyhow!("ros_interface: {m}"))?;
    let domain = match domain {
        Some(d) => d,
        None => dds::env_domain_id().map_err(|m| anyhow::anyhow!("ROS_DOMAIN_ID: {m}"))?,
    };
    let (tx, rx) = std::sync::mpsc::channel();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<anyhow::Result<()>>();
    std::thread::Builder::new()
        .name("rec-ros2".into())
        .spawn(move || {
            let setup = || -> anyhow::Result<_> {
                let ctx = dds::context(domain, &net)?;
                let mut node = dds::node(&ctx, &format!("recorder_{}", std::process::id()))?;
                let mut tasks = Vec::new();
                for (channel, topic, ty) in topics {
                    let v = Sub {
                        node: &mut node,
                        topic,
                        channel,
                        tx: tx.clone(),
                    };
                    tasks.push(types::with_type(ty, v).expect("parsed types are known")?);
                }
                let (spinner, rt) = dds::spinner_runtime(&mut node)?;
                Ok((ctx, node, tasks, spinner, rt))
            };
            match setup() {
                Ok((_ctx, _node, tasks, spinner, rt)) => {
                    let _ = ready_tx.send(Ok(()));
                    rt.block_on(async {
                        tokio::select! {
                            _ = spinner.spin() => {}
                            _ = futures::future::join_all(tasks) => {}
                        }
                    });
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            }
        })?;
    ready_rx
        .recv_timeout(Duration::from_secs(10))
        .map_err(|_| anyhow::anyhow!("the recorder's ROS 2 thread did not start"))??;
    Ok(rx)
}
