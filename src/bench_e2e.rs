//! `daji bench e2e`: end-to-end instruction latency on the realtime DAJI graph (MuJoCo G1 +
//! DAJI-Act + DAJI-Flow + ROS 2 bridge, launched by the supervisor): an instruction published
//! on ROS 2 `/daji/instruction` → the first control tick whose joint command comes from a
//! latent of that instruction (Act's `ExecutedIntent` carries the chunk's instruction id).
//! Baseline in the same run: the same switches sent on iceoryx2 (`daji say` without --ros),
//! which leaves out DDS. As root it runs in a private network namespace with only loopback.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use daji_msgs::{ExecutedIntent, Instruction};
use daji_nodes::intent::IntentSource;
use daji_nodes::ros2::dds::{self, Network};
use daji_runtime::executor::monotonic_ns;
use daji_runtime::telemetry::percentile;
use daji_runtime::transport::{topics, Transport};

const WARMUP: usize = 2;

/// Distinct instructions, cycled (each switch changes the text).
const PHRASES: [&str; 6] = [
    "walk forward",
    "turn left",
    "stand still",
    "wave your right hand",
    "walk in a circle",
    "raise both arms",
];

/// The graph as a temporary file beside it (relative paths keep working) with a unique name
/// and no recorder (the benchmark should not leave bags).
fn bench_graph(graph: &Path) -> anyhow::Result<(PathBuf, String)> {
    let text =
        std::fs::read_to_string(graph).map_err(|e| anyhow::anyhow!("{}: {e}", graph.display()))?;
    let mut doc: toml::Table = toml::from_str(&text)?;
    let name = format!("benche2e{}", std::process::id());
    if let Some(g) = doc.get_mut("graph").and_then(|g| g.as_table_mut()) {
        g.insert("name".into(), name.clone().into());
    }
    if let Some(nodes) = doc.get_mut("node").and_then(|n| n.as_array_mut()) {
        nodes.retain(|n| n.get("kind").and_then(|k| k.as_str()) != Some("recorder"));
        anyhow::ensure!(
            ["sim", "act", "flow", "ros2"].iter().all(|k| nodes
                .iter()
                .any(|n| n.get("kind").and_then(|x| x.as_str()) == Some(k))),
            "{}: the benchmark needs sim, act, flow and ros2 nodes",
            graph.display()
        );
    }
    let file = graph
        .parent()
        .unwrap_or(Path::new("."))
        .join(format!(".{name}.toml"));
    std::fs::write(&file, toml::to_string(&doc)?)?;
    Ok((file, name))
}

struct Stop(std::process::Child, PathBuf, String);

impl Drop for Stop {
    fn drop(&mut self) {
        // SIGINT: the supervisor stops its nodes in order.
        unsafe {
            libc::kill(self.0.id() as i32, libc::SIGINT);
        }
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(10) {
            if let Ok(Some(_)) = self.0.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
        let _ = std::fs::remove_file(&self.1);
        let _ = daji_runtime::transport::remove_graph_files(&self.2);
    }
}

pub fn run(graph: &Path, switches: usize, gap_s: f64) -> anyhow::Result<()> {
    anyhow::ensure!(
        switches > 0 && gap_s >= 0.5,
        "--switches > 0 and --gap ≥ 0.5 s"
    );
    if crate::bench::in_private_netns()? {
        return Ok(());
    }
    let (file, name) = bench_graph(graph)?;
    let log = std::env::temp_dir().join(format!("{name}.log"));
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    // SAFETY: prctl in the child before exec; if this benchmark dies, the supervisor gets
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
        .stdout(std::fs::File::create(&log)?)
        .stderr(std::fs::File::create(log.with_extension("err"))?)
        .spawn()?;
    let _stop = Stop(child, file.clone(), name.clone());
    println!(
        "e2e: {} launched as graph {name} (realtime; log {}), {}",
        graph.display(),
        log.display(),
        if crate::bench::in_netns() {
            "in a private network namespace (loopback only)"
        } else {
            "DDS restricted to loopback"
        }
    );
    let t = Transport::new(&name, &format!("bench-e2e-{}", std::process::id()))?;
    let executed = t.subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)?;
    let iox = t.publisher::<Instruction>(topics::INSTRUCTION)?;
    // The graph is up once Act executes chunks from Flow.
    let t0 = Instant::now();
    loop {
        anyhow::ensure!(
            t0.elapsed() < Duration::from_secs(120),
            "no chunk executed within 120 s of the launch (see {})",
            log.with_extension("err").display()
        );
        if let Ok(Some(e)) = executed.receive() {
            if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                break;
            }
        } else {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    println!("graph running after {:.1} s", t0.elapsed().as_secs_f64());
    // ROS 2 publisher.
    let ctx = dds::context(0, &Network::Loopback)?;
    let mut node = dds::node(&ctx, &format!("bench_e2e_{}", std::process::id()))?;
    let publisher = dds::publisher::<daji_msgs::ros::StringMsg>(
        &mut node,
        "/daji/instruction",
        &dds::qos(true, 10),
    )?;
    let (spinner, rt) = dds::spinner_runtime(&mut node)?;
    // The spinner on a thread of its own (the loop below is synchronous).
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
    // Discovery is two-sided: let the bridge learn this writer too.
    std::thread::sleep(Duration::from_secs(1));

    let mut current = 0u64;
    let drain = |current: &mut u64| {
        while let Ok(Some(e)) = executed.receive() {
            if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                *current = e.instruction_id;
            }
        }
    };
    let mut lat: [Vec<u64>; 2] = [Vec::new(), Vec::new()];
    let mut lost = [0usize; 2];
    for i in 0..2 * (switches + WARMUP) {
        let path = i % 2; // 0: ROS 2, 1: iceoryx2
        let text = PHRASES[i % PHRASES.len()];
        drain(&mut current);
        let before = current;
        let start = monotonic_ns();
        if path == 0 {
            publisher
                .publish(daji_msgs::ros::StringMsg { data: text.into() })
                .map_err(|e| anyhow::anyhow!("publish: {e}"))?;
        } else {
            let id = daji_msgs::now_ns();
            iox.publish(&Instruction::new(id, text, 0, 0).map_err(|e| anyhow::anyhow!("{e}"))?)?;
        }
        let mut got = None;
        while monotonic_ns() - start < 3_000_000_000 {
            match executed.receive() {
                Ok(Some(e)) => {
                    if IntentSource::from_u32(e.source) == Some(IntentSource::Chunk) {
                        current = e.instruction_id;
                        if e.instruction_id != before {
                            got = Some(monotonic_ns() - start);
                            break;
                        }
                    }
                }
                _ => std::thread::sleep(Duration::from_micros(500)),
            }
        }
        if i >= 2 * WARMUP {
            match got {
                Some(ns) => lat[path].push(ns),
                None => lost[path] += 1,
            }
        }
        // The gap is jittered over one chunk (300 ms) so that the switches land at every phase
        // of the chunk clock (a gap of a whole number of chunks would always hit the same one).
        let gap = ((gap_s + 0.3 * ((i as f64 * 0.618_034) % 1.0)) * 1e9) as u64;
        let left = gap - (monotonic_ns() - start).min(gap);
        std::thread::sleep(Duration::from_nanos(left));
    }
    println!(
        "{:<40} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6}",
        "instruction → first command from it", "p50 ms", "p95 ms", "p99 ms", "max ms", "n", "lost"
    );
    let mut p95 = [0.0; 2];
    for (k, label) in [
        "ROS 2 /daji/instruction (std_msgs/String)",
        "iceoryx2 (daji say, baseline)",
    ]
    .iter()
    .enumerate()
    {
        let v = &mut lat[k];
        v.sort_unstable();
        let ms = |q: f64| percentile(v, q) as f64 / 1e6;
        p95[k] = ms(0.95);
        println!(
            "{label:<40} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8} {:>6}",
            ms(0.5),
            ms(0.95),
            ms(0.99),
            v.last().copied().unwrap_or(0) as f64 / 1e6,
            v.len(),
            lost[k]
        );
    }
    println!(
        "ROS 2 adds {:+.1} ms at p95 over iceoryx2. Goal p95 ≤ 400 ms: {} ({:.1} ms). The new text reaches the chunk after the one executing (chunks last 300 ms), so ≤ 300 ms of the latency is waiting for the chunk boundary.",
        p95[0] - p95[1],
        if p95[0] <= 400.0 && lost[0] == 0 { "met" } else { "NOT met" },
        p95[0]
    );
    // Stop the graph, then leave without tearing down the DDS participant from under its
    // spinner thread (RustDDS logs an error per endpoint otherwise).
    drop(_stop);
    std::process::exit(0)
}
