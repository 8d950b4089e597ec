//! A graph launched by a benchmark: a temporary copy of a graph file (unique name, some node
//! kinds removed) run by `daji launch` as a child, stopped and cleaned when dropped.

use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

pub(crate) struct LaunchedGraph {
    child: Child,
    file: PathBuf,
    pub name: String,
    /// The supervisor's stderr (the nodes' logs).
    pub log: PathBuf,
}

impl LaunchedGraph {
    /// Launches `graph` as graph `<tag><pid>` without the nodes of kinds `drop`; the graph must
    /// hold every kind of `needs`. The copy lives beside the original so relative paths work.
    pub fn launch(graph: &Path, tag: &str, drop: &[&str], needs: &[&str]) -> anyhow::Result<Self> {
        Self::launch_edited(graph, tag, drop, needs, |_| {})
    }

    /// [`Self::launch`] with `edit` applied to each remaining node's table.
    pub fn launch_edited(
        graph: &Path,
        tag: &str,
        drop: &[&str],
        needs: &[&str],
        edit: impl Fn(&mut toml::Table),
    ) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(graph)
            .map_err(|e| anyhow::anyhow!("{}: {e}", graph.display()))?;
        let mut doc: toml::Table = toml::from_str(&text)?;
        let name = format!("{tag}{}", std::process::id());
        if let Some(g) = doc.get_mut("graph").and_then(|g| g.as_table_mut()) {
            g.insert("name".into(), name.clone().into());
        }
        let kind = |n: &toml::Value| n.get("kind").and_then(|k| k.as_str()).map(str::to_owned);
        if let Some(nodes) = doc.get_mut("node").and_then(|n| n.as_array_mut()) {
            nodes.retain(|n| !kind(n).is_some_and(|k| drop.contains(&k.as_str())));
            nodes
                .iter_mut()
                .filter_map(|n| n.as_table_mut())
                .for_each(&edit);
            for k in needs {
                anyhow::ensure!(
                    nodes.iter().any(|n| kind(n).as_deref() == Some(k)),
                    "{}: the benchmark needs a {k} node",
                    graph.display()
                );
            }
        }
        let file = graph
            .parent()
            .unwrap_or(Path::new("."))
            .join(format!(".{name}.toml"));
        std::fs::write(&file, toml::to_string(&doc)?)?;
        let log = std::env::temp_dir().join(format!("{name}.log"));
        let mut cmd = std::process::Command::new(std::env::current_exe()?);
        // SAFETY: prctl in the child before exec; if the benchmark dies, the supervisor gets
        // SIGINT and stops the graph (no orphaned nodes).
        unsafe {
            use std::os::unix::process::CommandExt;
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGINT);
                Ok(())
            });
        }
        let child = cmd
            .arg("launch")
            .arg(&file)
            .stdout(std::fs::File::create(log.with_extension("out"))?)
            .stderr(std::fs::File::create(&log)?)
            .spawn()?;
        Ok(Self {
            child,
            file,
            name,
            log,
        })
    }
}

impl Drop for LaunchedGraph {
    fn drop(&mut self) {
        // SIGINT: the supervisor stops its nodes in order.
        unsafe {
            libc::kill(self.child.id() as i32, libc::SIGINT);
        }
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.file);
        let _ = daji_runtime::transport::remove_graph_files(&self.name);
    }
}

/// A ROS 2 publisher of `/daji/instruction` on loopback, matched with the graph's bridge.
pub(crate) struct RosInstructions {
    // Field order: the publisher before the node it belongs to.
    publisher: ros2_client::Publisher<daji_msgs::ros::StringMsg>,
    _node: ros2_client::Node,
}

impl RosInstructions {
    /// Waits (≤ 30 s) for the bridge's subscription, then one more second so that the bridge
    /// also knows this writer (discovery is two-sided).
    pub fn connect(tag: &str, depth: usize) -> anyhow::Result<Self> {
        use daji_ros2::dds::{self, Network};
        let ctx = dds::context(0, &Network::Loopback)?;
        let mut node = dds::node(&ctx, &format!("{tag}_{}", std::process::id()))?;
        let publisher = dds::publisher::<daji_msgs::ros::StringMsg>(
            &mut node,
            "/daji/instruction",
            &dds::qos(true, depth),
        )?;
        let (spinner, rt) = dds::spinner_runtime(&mut node)?;
        // The spinner on a thread of its own (benchmarks are synchronous).
        std::thread::spawn(move || {
            if let Ok(srt) = tokio::runtime::Builder::new_current_thread()
                .enable_time()
                .build()
            {
                let _ = srt.block_on(spinner.spin());
            }
        });
        rt.block_on(async {
            tokio::time::timeout(
                Duration::from_secs(30),
                publisher.wait_for_subscription(&node),
            )
            .await
        })
        .map_err(|_| anyhow::anyhow!("the ros2 bridge did not subscribe to /daji/instruction"))?;
        std::thread::sleep(Duration::from_secs(1));
        Ok(Self {
            publisher,
            _node: node,
        })
    }

    pub fn say(&self, text: &str) -> anyhow::Result<()> {
        self.publisher
            .publish(daji_msgs::ros::StringMsg { data: text.into() })
            .map_err(|e| anyhow::anyhow!("publish: {e}"))
    }
}
