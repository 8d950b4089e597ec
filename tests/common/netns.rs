//! Private network namespaces for every test that starts DDS: loopback only (multicast routed
//! on `lo`), or two namespaces joined by a veth pair standing for two hosts. Needs root
//! (`ip netns`); removed on drop.

use std::ffi::OsStr;
use std::process::Command;

fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .expect("running ip (iproute2)");
    assert!(
        out.status.success(),
        "ip {}: {} (DDS tests need root and iproute2 to make a private network namespace)",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
}

pub struct Netns {
    pub name: String,
}

impl Netns {
    /// A namespace with only `lo` up and the multicast range routed on it.
    pub fn loopback(tag: &str) -> Self {
        let ns = Self::bare(tag);
        ip(&["-n", &ns.name, "route", "add", "224.0.0.0/4", "dev", "lo"]);
        ns
    }

    /// A namespace with `lo` up and nothing else.
    pub fn bare(tag: &str) -> Self {
        let name = format!("dj{tag}{}", std::process::id());
        let _ = Command::new("ip").args(["netns", "del", &name]).output();
        ip(&["netns", "add", &name]);
        ip(&["-n", &name, "link", "set", "lo", "up"]);
        Netns { name }
    }

    /// `program` run inside the namespace.
    pub fn cmd(&self, program: impl AsRef<OsStr>) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.name]).arg(program);
        c
    }

    /// The `daji` binary inside the namespace.
    pub fn daji(&self) -> Command {
        self.cmd(env!("CARGO_BIN_EXE_daji"))
    }

    /// `tests/ros2/peer.py` (Cyclone DDS for Python from .deps/) inside the namespace.
    pub fn peer(&self, args: &[&str]) -> Command {
        let root = env!("CARGO_MANIFEST_DIR");
        let mut c = self.cmd("python3");
        c.arg(format!("{root}/tests/ros2/peer.py"))
            .args(args)
            .env("PYTHONPATH", format!("{root}/.deps/cyclonedds/wheel"));
        c
    }

    /// Joins `a` and `b` with a veth pair: `a` gets 10.201.0.1/24 on `va`, `b` 10.201.0.2/24 on
    /// `vb`, multicast routed on the link. Returns the two interface names.
    pub fn link(a: &Netns, b: &Netns) -> (String, String) {
        let (va, vb) = (
            format!("va{}", std::process::id()),
            format!("vb{}", std::process::id()),
        );
        ip(&[
            "link", "add", &va, "netns", &a.name, "type", "veth", "peer", "name", &vb, "netns",
            &b.name,
        ]);
        for (ns, dev, addr) in [(a, &va, "10.201.0.1/24"), (b, &vb, "10.201.0.2/24")] {
            ip(&["-n", &ns.name, "addr", "add", addr, "dev", dev]);
            ip(&["-n", &ns.name, "link", "set", dev, "up"]);
            ip(&["-n", &ns.name, "route", "add", "224.0.0.0/4", "dev", dev]);
        }
        (va, vb)
    }

    /// Brings interface `dev` of this namespace down (cuts the link) or up.
    pub fn set_link(&self, dev: &str, up: bool) {
        ip(&[
            "-n",
            &self.name,
            "link",
            "set",
            dev,
            if up { "up" } else { "down" },
        ]);
        if up {
            // Routes over a device go with it when it goes down.
            let _ = self
                .cmd("ip")
                .args(["route", "replace", "224.0.0.0/4", "dev", dev])
                .output();
        }
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .output();
    }
}
