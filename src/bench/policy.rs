//! `daji bench policy`: the ONNX policy call and a full lockstep tick, in one run.

use std::path::Path;
use std::time::Instant;

use daji_control::policy::{PolicyController, PolicyParams};
use daji_runtime::config::{parse_params, Graph};
use daji_runtime::telemetry::percentile;
use daji_sim::G1Sim;

pub fn run(graph_path: &Path, ticks: usize) -> anyhow::Result<()> {
    let graph = Graph::load(graph_path, &daji_nodes::check_node)?;
    let base = graph_path.parent().unwrap_or(Path::new("."));
    let find = |kind: &str| {
        graph
            .config
            .nodes
            .iter()
            .enumerate()
            .find(|(_, n)| n.kind == kind)
    };
    let (pi, pn) = find("onnx-policy")
        .ok_or_else(|| anyhow::anyhow!("{}: no onnx-policy node", graph_path.display()))?;
    let p: PolicyParams = parse_params(graph_path, pi, &pn.params)?;
    let cfg = daji_sim::node::graph_sim_config(&graph, None)?;
    let mut policy = PolicyController::load(&base.join(&p.policy))?;
    policy
        .set_command([0.5, 0.0, 0.0])
        .map_err(anyhow::Error::msg)?;
    let mut sim = G1Sim::new(&cfg, Path::new("."))?;
    let mut raw = G1Sim::new(&cfg, Path::new("."))?;
    sim.log_torques(true);
    let (mut call, mut tick, mut physics) = (Vec::new(), Vec::new(), Vec::new());
    let mut state = sim.state();
    for _ in 0..ticks {
        let t0 = Instant::now();
        let cmd = policy.step(&state).map_err(anyhow::Error::msg)?;
        let t1 = Instant::now();
        sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
        let t2 = Instant::now();
        call.push((t1 - t0).as_nanos() as u64);
        tick.push((t2 - t0).as_nanos() as u64);
    }
    // Baseline: physics alone, replaying the same torques.
    let log = sim.log_torques(false).unwrap_or_default();
    for chunk in log.chunks(cfg.decimation as usize) {
        let t0 = Instant::now();
        for tau in chunk {
            raw.step_raw(tau);
        }
        physics.push(t0.elapsed().as_nanos() as u64);
    }
    println!(
        "policy: {} ({}), walking at 0.5 m/s, {ticks} lockstep ticks, 1 ONNX Runtime thread",
        policy.spec.name,
        p.policy.display()
    );
    println!("{:<52} {:>9} {:>9} {:>9}", "", "p50 µs", "p99 µs", "max µs");
    for (label, v) in [
        (
            "policy call (observation + ONNX + action → command)",
            &mut call,
        ),
        (
            "full lockstep tick (policy call + 4 physics steps)",
            &mut tick,
        ),
        ("baseline: 4 raw mj_step, same torques", &mut physics),
    ] {
        v.sort_unstable();
        println!(
            "{label:<52} {:>9.1} {:>9.1} {:>9.1}",
            percentile(v, 0.5) as f64 / 1e3,
            percentile(v, 0.99) as f64 / 1e3,
            *v.last().unwrap_or(&0) as f64 / 1e3
        );
    }
    println!(
        "robot {} (pelvis z {:.3} m); reference: ≈25 µs per call, ≈400 µs per tick",
        if state.privileged.base_pos[2] > 0.6 {
            "stayed up"
        } else {
            "FELL"
        },
        state.privileged.base_pos[2]
    );
    Ok(())
}
