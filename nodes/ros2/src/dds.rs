//! The DDS side of the bridge: a participant bound to the configured network, ROS 2 names and
//! QoS profiles. ros2-client runs on RustDDS, so no ROS 2 installation is needed.

use std::net::IpAddr;

use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use serde::{de::DeserializeOwned, Serialize};

use daji_msgs::ros::RosMessage;

/// Where DDS may talk: only loopback unless the user names an interface.
#[derive(Debug, Clone, PartialEq)]
pub enum Network {
    /// `lo`: nothing leaves the machine (the default).
    Loopback,
    /// Every interface, RustDDS's own default.
    All,
    /// These addresses (an interface's IPv4 addresses, or one given directly).
    Only(Vec<IpAddr>),
}

impl Network {
    /// Parses `params.interface`: "lo" / "loopback", "all", an IP address or an interface name.
    pub fn resolve(spec: &str) -> Result<Self, String> {
        match spec {
            "lo" | "loopback" => Ok(Network::Loopback),
            "all" => Ok(Network::All),
            s => {
                if let Ok(ip) = s.parse::<IpAddr>() {
                    return Ok(Network::Only(vec![ip]));
                }
                let ips = interface_addrs(s);
                if ips.is_empty() {
                    Err(format!(
                        "no network interface {s:?} with an IPv4 address (use \"lo\", \"all\", an interface name or an IP address)"
                    ))
                } else {
                    Ok(Network::Only(ips))
                }
            }
        }
    }

    fn addrs(&self) -> Option<Vec<IpAddr>> {
        match self {
            Network::Loopback => Some(vec![IpAddr::from([127, 0, 0, 1])]),
            Network::All => None,
            Network::Only(v) => Some(v.clone()),
        }
    }
}

/// IPv4 addresses of interface `name` (getifaddrs).
fn interface_addrs(name: &str) -> Vec<IpAddr> {
    let mut out = Vec::new();
    let mut ifap: *mut libc::ifaddrs = std::ptr::null_mut();
    // SAFETY: getifaddrs fills a linked list we only read and then free with freeifaddrs.
    unsafe {
        if libc::getifaddrs(&mut ifap) != 0 {
            return out;
        }
        let mut p = ifap;
        while !p.is_null() {
            let ifa = &*p;
            if !ifa.ifa_addr.is_null()
                && (*ifa.ifa_addr).sa_family as i32 == libc::AF_INET
                && std::ffi::CStr::from_ptr(ifa.ifa_name).to_bytes() == name.as_bytes()
            {
                let sin = &*(ifa.ifa_addr as *const libc::sockaddr_in);
                out.push(IpAddr::from(
                    u32::from_be(sin.sin_addr.s_addr).to_be_bytes(),
                ));
            }
            p = ifa.ifa_next;
        }
        libc::freeifaddrs(ifap);
    }
    out
}

/// `ROS_DOMAIN_ID` as ROS 2 reads it (unset or empty: 0).
pub fn env_domain_id() -> Result<u16, String> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => v
            .trim()
            .parse::<u16>()
            .ok()
            .filter(|d| *d <= 232)
            .ok_or_else(|| format!("ROS_DOMAIN_ID={v:?} is not a domain id 0..=232")),
        _ => Ok(0),
    }
}

/// A ROS 2 context on `domain`, restricted to `net`.
pub fn context(domain: u16, net: &Network) -> anyhow::Result<Context> {
    let mut b = DomainParticipantBuilder::new(domain);
    if let Some(addrs) = net.addrs() {
        b = b.with_only_networks(addrs);
    }
    let dp = b
        .build()
        .map_err(|e| anyhow::anyhow!("DDS participant (domain {domain}, {net:?}): {e}"))?;
    Context::from_domain_participant(dp).map_err(|e| anyhow::anyhow!("ROS 2 context: {e}"))
}

pub fn node(ctx: &Context, name: &str) -> anyhow::Result<Node> {
    let n = NodeName::new("/daji", name).map_err(|e| anyhow::anyhow!("node name {name:?}: {e}"))?;
    ctx.new_node(n, NodeOptions::new())
        .map_err(|e| anyhow::anyhow!("ROS 2 node {name:?}: {e:?}"))
}

/// The node's spinner and a current-thread tokio runtime (with timers) to drive it and the
/// endpoint's own futures: what every daji ROS 2 endpoint needs (bridge, recorder,
/// `daji say --ros`, benchmarks).
pub fn spinner_runtime(
    node: &mut Node,
) -> anyhow::Result<(ros2_client::Spinner, tokio::runtime::Runtime)> {
    let spinner = node
        .spinner()
        .map_err(|e| anyhow::anyhow!("ROS 2 spinner: {e:?}"))?;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()?;
    Ok((spinner, rt))
}

/// QoS of a sensor stream (best-effort) or a command / intent stream (reliable), keep-last.
pub fn qos(reliable: bool, depth: usize) -> QosProfile {
    let q = QosProfile::subscription_default()
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth });
    if reliable {
        // Never block the bridge's loop on a slow reader: a full window drops and counts.
        q.reliability(Reliability::Reliable {
            when_full: WhenFull::Fail,
        })
    } else {
        q.reliability_best_effort()
    }
}

/// QoS of a latched topic (`/robot_description`, `/tf_static`): reliable, transient local,
/// keep last 1, so a reader that joins later still gets the one message.
pub fn latched_qos() -> QosProfile {
    QosProfile::subscription_default()
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 })
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Fail,
        })
}

/// Splits `/daji/instruction` into ROS namespace and base name.
fn ros_name(topic: &str) -> anyhow::Result<Name> {
    let t = topic.trim_end_matches('/');
    let (ns, base) = match t.rfind('/') {
        Some(i) => (&t[..i.max(1)], &t[i + 1..]),
        None => ("/", t),
    };
    let ns = if ns.starts_with('/') {
        ns.to_string()
    } else {
        format!("/{ns}")
    };
    Name::new(&ns, base).map_err(|e| anyhow::anyhow!("ROS topic name {topic:?}: {e}"))
}

fn type_name<M: RosMessage>() -> MessageTypeName {
    let mut parts = M::ROS_TYPE.split('/');
    let pkg = parts.next().unwrap_or_default();
    let name = parts.next_back().unwrap_or_default();
    MessageTypeName::new(pkg, name)
}

pub fn publisher<M: RosMessage + Serialize>(
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
) -> anyhow::Result<Publisher<M>> {
    let t = node
        .create_topic(&ros_name(topic)?, type_name::<M>(), qos)
        .map_err(|e| anyhow::anyhow!("topic {topic}: {e}"))?;
    node.create_publisher::<M>(&t, Some(qos.clone()))
        .map_err(|e| anyhow::anyhow!("publisher on {topic}: {e}"))
}

pub fn subscription<M: RosMessage + DeserializeOwned + 'static>(
    node: &mut Node,
    topic: &str,
    qos: &QosProfile,
) -> anyhow::Result<Subscription<M>> {
    let t = node
        .create_topic(&ros_name(topic)?, type_name::<M>(), qos)
        .map_err(|e| anyhow::anyhow!("topic {topic}: {e}"))?;
    node.create_subscription::<M>(&t, Some(qos.clone()))
        .map_err(|e| anyhow::anyhow!("subscription on {topic}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_and_networks() {
        assert_eq!(
            ros_name("/daji/instruction").unwrap().to_string(),
            "/daji/instruction"
        );
        assert_eq!(ros_name("/lowcmd").unwrap().to_string(), "/lowcmd");
        assert_eq!(Network::resolve("lo").unwrap(), Network::Loopback);
        assert_eq!(
            Network::resolve("10.1.2.3").unwrap(),
            Network::Only(vec![IpAddr::from([10, 1, 2, 3])])
        );
        assert!(Network::resolve("no-such-if0")
            .unwrap_err()
            .contains("no-such-if0"));
        assert_eq!(
            type_name::<daji_msgs::ros::StringMsg>().dds_msg_type(),
            "std_msgs::msg::dds_::String_"
        );
    }
}
