//! `daji status`: a table of the graph's live nodes from their `NodeStatus` telemetry.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use daji_msgs::NodeStatus;
use daji_runtime::transport::{topics, Transport};

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1e3)
}

/// "p50/p99/max" in µs.
fn triple(t: &daji_msgs::status::TimingStats) -> String {
    format!("{}/{}/{}", us(t.p50_ns), us(t.p99_ns), us(t.max_ns))
}

fn print_table(graph: &str, nodes: &BTreeMap<String, (NodeStatus, Instant)>) {
    println!("graph {graph}: {} node(s) reporting (times in µs; RATE in Hz; RT bits: 1 FIFO, 2 mlock, 4 affinity, 8 best-effort)", nodes.len());
    println!(
        "{:<16} {:<14} {:>7} {:<8} {:>7} {:>8} {:>24} {:>24} {:>6} {:>3}",
        "NODE",
        "KIND",
        "PID",
        "HEALTH",
        "RATE",
        "CYCLES",
        "PERIOD ERR p50/p99/max",
        "COMPUTE p50/p99/max",
        "MISSES",
        "RT"
    );
    for (name, (s, seen)) in nodes {
        let stale = seen.elapsed() > Duration::from_secs(3);
        let rate = if s.period_ns > 0 {
            format!("{:.1}", 1e9 / s.period_ns as f64)
        } else {
            "event".into()
        };
        let health = if stale {
            "stale"
        } else {
            s.health().map_or("invalid", |h| h.as_str())
        };
        println!(
            "{:<16} {:<14} {:>7} {:<8} {:>7} {:>8} {:>24} {:>24} {:>6} {:>3}",
            name,
            s.kind(),
            s.pid,
            health,
            rate,
            s.cycles,
            triple(&s.period_error),
            triple(&s.compute),
            s.deadline_misses,
            s.rt_flags
        );
        let m = s.message();
        if !m.is_empty() {
            println!("{:<16} └ {m}", "");
        }
    }
}

pub fn run(graph: &str, watch: bool) -> ExitCode {
    daji_runtime::signal::install();
    let name = format!("daji-status-{}", std::process::id());
    let t = match Transport::new(graph, &name) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("daji: error: {e}");
            return ExitCode::from(2);
        }
    };
    let sub = match t.subscriber::<NodeStatus>(topics::DIAGNOSTICS) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("daji: error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let mut nodes: BTreeMap<String, (NodeStatus, Instant)> = BTreeMap::new();
    loop {
        // Nodes publish once a second: listen a little longer than that.
        let until = Instant::now() + Duration::from_millis(1300);
        while Instant::now() < until && daji_runtime::signal::requested().is_none() {
            sub.wait(Duration::from_millis(100));
            while let Ok(Some(s)) = sub.receive() {
                nodes.insert(s.name(), (*s, Instant::now()));
            }
        }
        if watch {
            print!("\x1b[2J\x1b[H");
        }
        print_table(graph, &nodes);
        if !watch || daji_runtime::signal::requested().is_some() {
            break;
        }
    }
    if nodes.is_empty() {
        eprintln!("daji: no node of graph '{graph}' reported within 1.3 s (is it running?)");
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}
