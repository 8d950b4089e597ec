//! `daji bench act`: one full DAJI-Act tick (observation + E_prop + 2 DDIM denoiser calls +
//! post-processing + safety layer) on the paper-size network, on states of the simulated G1,
//! against the independent numpy reference on the same weights and inputs (single thread),
//! in the same run.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use daji_control::act::{ActController, ActParams, Precision, Trigger};
use daji_control::nn::TensorWriter;
use daji_msgs::Rng;
use daji_msgs::{IntentChunk, Message, CHUNK_LEN, LATENT_DIM};
use daji_runtime::config::Graph;
use daji_runtime::telemetry::percentile;
use daji_sim::G1Sim;

pub fn run(
    model: Option<PathBuf>,
    graph: &Path,
    ticks: usize,
    reference_ticks: usize,
) -> anyhow::Result<()> {
    let tmp = std::env::temp_dir().join(format!("daji-bench-act-{}", std::process::id()));
    let model = match model {
        Some(m) => m,
        None => crate::act_cmd::init(
            &tmp.join("model"),
            1,
            Path::new("configs/policies/holosoma_g1_walk.toml"),
            true,
            1.0,
        )?,
    };
    let params = |precision| ActParams {
        urdf: daji_msgs::assets::g1_urdf(),
        trigger: Trigger::State,
        precision,
        ..ActParams::new(std::fs::canonicalize(&model).unwrap_or(model.clone()))
    };
    let g = Graph::load(graph, &daji_nodes::check_node)?;
    let cfg = daji_sim::node::graph_sim_config(&g, None)?;
    let mut results = Vec::new();
    for precision in [Precision::F32, Precision::F16] {
        let mut ctl = ActController::load(params(precision), Path::new("configs"))?;
        let is_f16 = ctl.model.net.is_f16();
        if precision == Precision::F16 && !is_f16 {
            println!("(no half-precision kernel on this CPU: the f16 row runs f32)");
        }
        let mut sim = G1Sim::new(&cfg, Path::new("."))?;
        let times = rollout(&mut ctl, &mut sim, ticks, None, None)?;
        // Components on fixed inputs (the same for both precisions).
        let arch = ctl.model.manifest.arch.clone();
        let mut rng = Rng::new(6);
        let obs: Vec<f32> = (0..arch.d_prop).map(|_| rng.gaussian() as f32).collect();
        let z: Vec<f32> = (0..LATENT_DIM).map(|_| rng.gaussian() as f32).collect();
        let noise: Vec<f32> = (0..arch.d_act).map(|_| rng.gaussian() as f32).collect();
        let mut feat = vec![0.0; arch.d_feat()];
        let mut act = vec![0.0; arch.d_act];
        let (mut e_prop, mut decode) = (Vec::new(), Vec::new());
        for _ in 0..ticks {
            let t0 = Instant::now();
            ctl.model.net.e_prop(&obs, &mut feat);
            let t1 = Instant::now();
            ctl.model.net.decode(&feat, &z, &noise, &mut act);
            decode.push(t1.elapsed().as_nanos() as u64);
            e_prop.push((t1 - t0).as_nanos() as u64);
        }
        results.push((
            is_f16,
            times,
            e_prop,
            decode,
            act,
            (obs, z, noise),
            ctl.model.clone(),
        ));
    }
    let (obs, z, noise) = results[0].5.clone();
    let results_f32_action = results[0].4.clone();
    let m = results[0].6.clone();
    let arch = m.manifest.arch.clone();
    let f16_err = results[0]
        .4
        .iter()
        .zip(&results[1].4)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);

    // The deployed precision paced at the control rate, as a live graph runs it.
    let paced = |warm: Option<Duration>| -> anyhow::Result<Vec<u64>> {
        let mut ctl = ActController::load(params(Precision::F16), Path::new("configs"))?;
        let mut sim = G1Sim::new(&cfg, Path::new("."))?;
        let period = Duration::from_nanos(ctl.dt_ns());
        rollout(
            &mut ctl,
            &mut sim,
            (ticks / 10).max(100),
            Some(period),
            warm,
        )
    };
    let lead = Duration::from_micros(ActParams::new(PathBuf::new()).prewarm_us);
    let (paced_cold, paced_warm) = (paced(None)?, paced(Some(lead))?);

    // Framework engine: candle (CPU, one thread) on the same weights and inputs.
    let candle_times = {
        use candle_core::{Device, Tensor};
        let dev = Device::Cpu;
        let weights = m.file.parent().unwrap().join(&m.manifest.weights);
        let cn = daji_offline::act_candle::ActNetCandle::load(arch.clone(), &weights, &dev)?;
        let mut v = Vec::new();
        let mut out = Vec::new();
        for _ in 0..reference_ticks.max(100) {
            let t0 = Instant::now();
            let o = Tensor::from_slice(&obs, (1, obs.len()), &dev)?;
            let zt = Tensor::from_slice(&z[..arch.d_z], (1, arch.d_z), &dev)?;
            let nt = Tensor::from_slice(&noise, (1, noise.len()), &dev)?;
            let feat = cn.e_prop(&o)?;
            out = cn
                .decode(&feat, &zt, &nt)?
                .flatten_all()?
                .to_vec1::<f32>()?;
            v.push(t0.elapsed().as_nanos() as u64);
        }
        let err = out
            .iter()
            .zip(&results_f32_action)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        (v, err)
    };

    // The numpy reference on the same weights and inputs.
    std::fs::create_dir_all(&tmp)?;
    let inputs = tmp.join("inputs.safetensors");
    let mut w = TensorWriter::default();
    w.add("obs", &[arch.d_prop], &obs);
    w.add("z", &[arch.d_z], &z[..arch.d_z]);
    w.add("noise", &[arch.d_act], &noise);
    w.write(&inputs)?;
    let root = std::env::current_dir()?;
    let out = daji_reference::command(&root, "daji_act_ref.py")
        .arg("bench")
        .arg(&m.file)
        .arg(&inputs)
        .arg(reference_ticks.to_string())
        .output()
        .map_err(|e| anyhow::anyhow!("cannot run python3: {e}"))?;
    anyhow::ensure!(
        out.status.success(),
        "numpy reference failed (run scripts/setup.sh for .deps/numpy): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    let ref_p50 = r["p50_ns"].as_u64().unwrap_or(0);
    let ref_p99 = r["p99_ns"].as_u64().unwrap_or(0);
    let _ = std::fs::remove_dir_all(&tmp);

    println!(
        "CPU: {} ({} cores); kernels: {} (this CPU runs: {})",
        super::common::cpu_model(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        daji_control::nn::kernel_name(),
        daji_control::nn::supported_kernels().join(", ")
    );
    println!(
        "model: {} — paper-size (E_prop {:?}, {}×{} AdaLN denoiser, {} DDIM steps)",
        m.describe(),
        arch.prop_hidden,
        arch.blocks,
        arch.width,
        arch.sampling_steps,
    );
    println!(
        "{ticks} ticks on the lockstep G1 ({}) per precision, 1 thread",
        graph.display()
    );
    println!("{:<62} {:>9} {:>9} {:>9}", "", "p50 µs", "p99 µs", "max µs");
    let row = |label: &str, mut v: Vec<u64>| {
        v.sort_unstable();
        let p50 = percentile(&v, 0.5);
        println!(
            "{label:<62} {:>9.1} {:>9.1} {:>9.1}",
            p50 as f64 / 1e3,
            percentile(&v, 0.99) as f64 / 1e3,
            *v.last().unwrap_or(&0) as f64 / 1e3
        );
        p50
    };
    let mut p50s = Vec::new();
    for (is_f16, times, e_prop, decode, ..) in results {
        let w = if is_f16 { "f16 weights" } else { "f32 weights" };
        p50s.push((
            w,
            row(
                &format!("full tick, {w} (obs+E_prop+2 DDIM+post+safety)"),
                times,
            ),
        ));
        row("  E_prop alone", e_prop);
        row("  DDIM decode alone (2 denoiser calls)", decode);
    }
    row(
        "full tick, deployed precision, paced at 50 Hz (idle between)",
        paced_cold,
    );
    row(
        &format!(
            "  the same, weights prewarmed {} µs before",
            lead.as_micros()
        ),
        paced_warm,
    );
    println!(
        "{:<62} {:>9.1} {:>9.1} {:>9}",
        format!(
            "reference: numpy {} E_prop + decode + post, 1 thread",
            r["numpy"].as_str().unwrap_or("?")
        ),
        ref_p50 as f64 / 1e3,
        ref_p99 as f64 / 1e3,
        "-"
    );
    println!(
        "f16 vs f32 weights: max |Δ action| = {f16_err:.2e} (raw action units) on the fixed input"
    );
    let candle_p50 = row(
        "engine candle 0.11 (CPU, 1 thread): E_prop + decode",
        candle_times.0,
    );
    println!(
        "candle vs native f32: max |Δ action| = {:.2e}",
        candle_times.1
    );
    for (w, p50) in p50s.iter().copied() {
        let speedup = ref_p50 as f64 / p50.max(1) as f64;
        println!(
            "{w}: {speedup:.1}× the reference; goal p50 ≤ 150 µs and ≥ 5×: {}",
            if p50 <= 150_000 && speedup >= 5.0 {
                "met"
            } else {
                "NOT met"
            }
        );
    }
    println!(
        "engines, p50: native {:.0} µs (full tick, f16 weights) / candle {:.0} µs / numpy {:.0} µs (E_prop + decode only) → native kernels",
        p50s.last().map_or(0, |p| p.1) as f64 / 1e3,
        candle_p50 as f64 / 1e3,
        ref_p50 as f64 / 1e3
    );
    println!("paper: 4.71 ms per DAJI-Act step on CPU");
    Ok(())
}

/// `ticks` control ticks on the lockstep G1 with random chunks, each tick timed; with `pace`,
/// each tick starts at the next multiple of `pace` (the CPU idles in between, as in a live
/// graph, where caches and predictors go cold between states); with `warm` as well, the
/// weights are read into cache that long before each tick (Act's `prewarm_us`).
fn rollout(
    ctl: &mut ActController,
    sim: &mut G1Sim,
    ticks: usize,
    pace: Option<Duration>,
    warm: Option<Duration>,
) -> anyhow::Result<Vec<u64>> {
    let mut rng = Rng::new(5);
    let dt = ctl.dt_ns();
    let mut state = sim.state();
    let mut next_chunk = state.robot_time_ns;
    let mut index = 0;
    let mut times = Vec::with_capacity(ticks);
    let start = Instant::now();
    for k in 0..ticks {
        while next_chunk <= state.robot_time_ns + dt {
            let mut c = IntentChunk::zeroed();
            c.chunk_index = index;
            c.first_frame_ns = next_chunk;
            c.latents
                .iter_mut()
                .flatten()
                .for_each(|v| *v = rng.gaussian() as f32);
            ctl.push_chunk(&c).map_err(anyhow::Error::msg)?;
            index += 1;
            next_chunk += CHUNK_LEN as u64 * dt;
        }
        if let Some(p) = pace {
            let release = start + p * (k as u32 + 1);
            if let Some(lead) = warm {
                let warm_at = release - lead;
                std::thread::sleep(warm_at.saturating_duration_since(Instant::now()));
                std::hint::black_box(ctl.model.net.touch());
            }
            std::thread::sleep(release.saturating_duration_since(Instant::now()));
        }
        let t0 = Instant::now();
        let tick = ctl.tick(&state);
        times.push(t0.elapsed().as_nanos() as u64);
        anyhow::ensure!(
            tick.command.is_valid(),
            "invalid command at tick {}",
            state.tick
        );
        sim.tick(Some(&tick.command), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    Ok(times)
}
