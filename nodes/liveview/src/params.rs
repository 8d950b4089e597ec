//! The live view's parameters: where it listens, the robot model it serves, how much it sends.

use std::net::IpAddr;

use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveViewParams {
    /// Address to listen on: loopback by default (nothing outside the machine sees the robot);
    /// "0.0.0.0" or an interface address to let other machines connect.
    pub address: String,
    /// TCP port (8765: what the Foxglove app tries first).
    pub port: u16,
    /// The robot's URDF (relative to the graph file): its meshes are served to the client.
    pub urdf: String,
    /// Latent dimensions sent on `/daji/intent` (the plot shows a few).
    pub latent_dims: usize,
    /// Messages a client may have queued before the oldest are dropped (a slow client loses
    /// messages; it never slows the graph).
    pub backlog: usize,
}

impl Default for LiveViewParams {
    fn default() -> Self {
        Self {
            address: "127.0.0.1".into(),
            port: 8765,
            urdf: daji_msgs::assets::g1_urdf().to_string_lossy().into_owned(),
            latent_dims: 4,
            backlog: 256,
        }
    }
}

impl LiveViewParams {
    pub fn check(&self) -> Result<(), (String, String)> {
        self.address.parse::<IpAddr>().map_err(|_| {
            (
                "address".to_string(),
                format!(
                    "expected an IP address (\"127.0.0.1\", \"0.0.0.0\"), found {:?}",
                    self.address
                ),
            )
        })?;
        if !(1..=daji_msgs::LATENT_DIM).contains(&self.latent_dims) {
            return Err((
                "latent_dims".into(),
                format!(
                    "expected 1..={}, found {}",
                    daji_msgs::LATENT_DIM,
                    self.latent_dims
                ),
            ));
        }
        if !(8..=65536).contains(&self.backlog) {
            return Err((
                "backlog".into(),
                format!("expected 8..=65536, found {}", self.backlog),
            ));
        }
        Ok(())
    }
}
