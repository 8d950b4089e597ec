//! `daji bench sim`: how fast the simulated G1 runs in lockstep, against raw MuJoCo stepping
//! of the same model along the same trajectory.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use daji_control::posture::{posture_command, PostureParams};
use daji_msgs::RobotState;
use daji_runtime::config::Graph;
use daji_runtime::transport::{self, topics, Transport};
use daji_sim::G1Sim;

pub fn run(ticks: u64, graph_path: &Path, arrival_spin_us: u32) -> anyhow::Result<()> {
    anyhow::ensure!(ticks >= 10, "--ticks must be at least 10");
    let graph = Graph::load(graph_path, &daji_nodes::check_node)?;
    let mut cfg = daji_sim::node::graph_sim_config(&graph, None)?;
    let model = cfg.model.canonicalize()?;
    cfg.model = model.clone();
    let params = graph
        .config
        .nodes
        .iter()
        .find(|n| n.kind == "sim")
        .map(|n| n.params.clone())
        .unwrap_or_default();
    let dt = cfg.physics_dt * cfg.decimation as f64;
    println!(
        "sim: {} (physics dt {} s × {}), standing under the posture controller, {ticks} control ticks; CPU: {}",
        model.display(),
        cfg.physics_dt,
        cfg.decimation,
        super::common::cpu_model()
    );

    // 1 and 2, interleaved in rounds so that machine noise hits both alike:
    // daji's sim in-process (command in, PD at every physics step, modes, sensors, state out),
    // then raw mj_step replaying exactly the torques that round applied, from the same state.
    const ROUNDS: u64 = 5;
    let posture = PostureParams::default();
    let per_round = ticks.div_ceil(ROUNDS);
    let mut sim_ns = Vec::with_capacity((per_round * ROUNDS) as usize);
    let mut raw_ns = Vec::with_capacity((per_round * ROUNDS) as usize);
    let mut stayed_up = true;
    let mut drift: f64 = 0.0;
    let mut last_z = 0.0;
    for _ in 0..ROUNDS {
        let mut sim = G1Sim::new(&cfg, Path::new("."))?;
        let mut raw = G1Sim::new(&cfg, Path::new("."))?;
        sim.log_torques(true);
        let mut state = sim.state();
        let q0 = state.joints.q;
        for _ in 0..per_round {
            let t = Instant::now();
            let cmd = posture_command(&posture, &q0, 0, &state);
            let now = (sim.sim_time() * 1e9).round() as u64;
            sim.tick(Some(&cmd), now);
            state = sim.state();
            sim_ns.push(t.elapsed().as_nanos() as u64);
        }
        let log = sim.log_torques(false).unwrap_or_default();
        for tick in log.chunks(cfg.decimation as usize) {
            let t = Instant::now();
            for tau in tick {
                raw.step_raw(tau);
            }
            raw_ns.push(t.elapsed().as_nanos() as u64);
        }
        stayed_up &= state.privileged.base_pos[2] > 0.7;
        last_z = state.privileged.base_pos[2];
        drift = drift.max((raw.pelvis_height() - sim.pelvis_height()).abs());
    }

    // 3. The lockstep graph: sim and posture as two processes over iceoryx2, sleeping on
    // every event, then polling for the answer that is due (`rt.arrival_spin_us`).
    let mut graph_ns = lockstep_graph(&params, &model, ticks, 0)?;
    let mut spin_ns = lockstep_graph(&params, &model, ticks, arrival_spin_us)?;
    let pct = |v: &mut Vec<u64>, q: f64| {
        v.sort_unstable();
        daji_runtime::telemetry::percentile(v, q) as f64 / 1e3
    };
    let (raw50, raw99) = (pct(&mut raw_ns, 0.5), pct(&mut raw_ns, 0.99));
    println!(
        "{:<44} {:>9} {:>9} {:>9} {:>11} {:>9}",
        "path (per control tick)", "p50 µs", "p99 µs", "ticks/s", "real time", "vs raw"
    );
    let row = |label: &str, v: &mut Vec<u64>| -> Option<(f64, f64)> {
        if v.is_empty() {
            println!("{label:<44} no data");
            return None;
        }
        let (p50, p99) = (pct(v, 0.5), pct(v, 0.99));
        let vs = if label.starts_with("raw") {
            "—".to_string()
        } else {
            format!("{:+.1}%", (p50 / raw50 - 1.0) * 100.0)
        };
        println!(
            "{label:<44} {p50:>9.1} {p99:>9.1} {:>9.0} {:>10.1}× {vs:>9}",
            1e6 / p50,
            dt * 1e6 / p50
        );
        Some((p50, p99))
    };
    row(
        &format!("raw mj_step × {} (baseline)", cfg.decimation),
        &mut raw_ns,
    );
    let in_proc =
        row("G1Sim::tick in-process (PD, modes, sensors)", &mut sim_ns).map_or(f64::NAN, |r| r.0);
    let graph =
        row("lockstep graph: sim ⇄ posture, 2 processes", &mut graph_ns).map_or(f64::NAN, |r| r.0);
    let spun = row(
        &format!("  the same, arrival spin {arrival_spin_us} µs"),
        &mut spin_ns,
    )
    .map_or(f64::NAN, |r| r.0);
    println!(
        "robot {} (pelvis z {last_z:.3} m); raw replay matches the sim's trajectory to {drift:.1e} m; raw p99 {raw99:.1} µs",
        if stayed_up { "stayed up" } else { "FELL" },
    );
    let overhead = in_proc / raw50 - 1.0;
    let rt = dt * 1e6 / graph.min(spun);
    println!(
        "goal: sim overhead ≤ 20% over raw stepping ({:+.1}%) and ≥ 20× real time in lockstep ({rt:.1}×): {}",
        overhead * 100.0,
        if overhead <= 0.2 && rt >= 20.0 { "met" } else { "NOT met" }
    );
    let lockstep = spun / raw50 - 1.0;
    println!(
        "goal: lockstep graph ≤ 15% over raw stepping (sleeping {:+.1}%, arrival spin {:+.1}%): {}",
        (graph / raw50 - 1.0) * 100.0,
        lockstep * 100.0,
        if lockstep <= 0.15 { "met" } else { "NOT met" }
    );
    Ok(())
}

/// Tick-to-tick intervals (ns) of the lockstep graph sim ⇄ posture, two processes over
/// iceoryx2, each polling `spin_us` for the answer that is due (0: sleep on every event).
fn lockstep_graph(
    params: &toml::Table,
    model: &Path,
    ticks: u64,
    spin_us: u32,
) -> anyhow::Result<Vec<u64>> {
    let graph_name = format!("benchsim{}s{spin_us}", std::process::id());
    let mut params = params.clone();
    params.insert("mode".into(), toml::Value::String("lockstep".into()));
    params.insert(
        "model".into(),
        toml::Value::String(model.display().to_string()),
    );
    let text = format!(
        "[graph]\nname = \"{graph_name}\"\n[[node]]\nname = \"sim\"\nkind = \"sim\"\nrespawn = \"never\"\n\
         rt = {{ arrival_spin_us = {spin_us} }}\nparams = {}\n\
         [[node]]\nname = \"posture\"\nkind = \"posture\"\ndepends_on = [\"sim\"]\nrespawn = \"never\"\n\
         rt = {{ arrival_spin_us = {spin_us} }}\n",
        toml::Value::Table(params)
    );
    let file = std::env::temp_dir().join(format!("{graph_name}.toml"));
    std::fs::write(&file, text)?;
    let t_obs = Transport::new(&graph_name, "bench-observer")?;
    let sub = t_obs.subscriber::<RobotState>(topics::ROBOT_STATE)?;
    let mut launch = Command::new(std::env::current_exe()?)
        .arg("launch")
        .arg(&file)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    // Tick-to-tick intervals of the state stream, after a warm-up.
    let (warm, end) = (20u64, 20 + ticks);
    let mut graph_ns = Vec::with_capacity(ticks as usize);
    let mut prev: Option<(Instant, u64)> = None;
    let deadline = Instant::now() + Duration::from_secs(120);
    while prev.is_none_or(|(_, k)| k < end) && Instant::now() < deadline {
        sub.wait(Duration::from_millis(50));
        while let Ok(Some(s)) = sub.receive() {
            let now = Instant::now();
            if let Some((t, k)) = prev {
                if k >= warm && s.tick > k {
                    let per = (now - t).as_nanos() as u64 / (s.tick - k);
                    graph_ns.extend(std::iter::repeat_n(per, (s.tick - k) as usize));
                }
            }
            prev = Some((now, s.tick));
        }
    }
    // SAFETY: signalling our own child.
    unsafe { libc::kill(launch.id() as i32, libc::SIGINT) };
    let _ = launch.wait();
    drop(sub);
    drop(t_obs);
    let _ = transport::remove_graph_files(&graph_name);
    let _ = std::fs::remove_file(&file);
    Ok(graph_ns)
}
