//! `daji render`: pictures of the simulated G1 without running a graph — a PNG of the initial
//! pose, or a GIF of a deterministic in-process lockstep run under the posture controller.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use daji_control::posture::{posture_command, PostureParams};
use daji_runtime::config::Graph;
use daji_sim::{G1Sim, GifWriter, Renderer};

// `daji render`'s arguments (its help text is the variant's doc comment in main.rs).
#[derive(clap::Args)]
pub struct RenderArgs {
    /// Graph file with a `sim` node (its model and overrides are used).
    #[arg(default_value = "configs/g1_sim.toml")]
    pub graph: PathBuf,
    #[arg(long, default_value = "robot.png")]
    pub out: PathBuf,
    /// GIF: seconds of robot time.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// GIF: frames per second of robot time.
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
    #[arg(long, default_value_t = 320)]
    pub width: usize,
    #[arg(long, default_value_t = 240)]
    pub height: usize,
}

pub fn run(a: &RenderArgs) -> anyhow::Result<()> {
    let graph = Graph::load(&a.graph, &daji_nodes::check_node)?;
    let cfg = daji_sim::node::graph_sim_config(&graph, None)?;
    let mut sim = G1Sim::new(&cfg, Path::new("."))?;
    let mut renderer = Renderer::new(
        Arc::clone(sim.model()),
        sim.map().clone(),
        a.width,
        a.height,
        cfg.initial_height,
    )?;
    let is_gif = a
        .out
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gif"));
    if !is_gif {
        renderer.save_png(&sim.state(), &a.out)?;
        println!(
            "wrote {} ({}×{}, initial pose)",
            a.out.display(),
            a.width,
            a.height
        );
        return Ok(());
    }
    anyhow::ensure!(
        a.seconds > 0.0 && a.fps > 0.0 && a.fps <= 50.0,
        "--seconds > 0 and 0 < --fps ≤ 50"
    );
    let mut gif = GifWriter::create(&a.out, a.width, a.height, a.fps)?;
    let posture = PostureParams::default();
    let mut state = sim.state();
    let q0 = state.joints.q;
    let dt = cfg.physics_dt * cfg.decimation as f64;
    let ticks = (a.seconds / dt).round() as u64;
    let every = ((1.0 / a.fps) / dt).round().max(1.0) as u64;
    let t0 = Instant::now();
    let mut render_s = 0.0;
    for k in 0..=ticks {
        if k % every == 0 {
            let t = Instant::now();
            let rgb = renderer.render(&state)?.to_vec();
            render_s += t.elapsed().as_secs_f64();
            gif.add(&rgb)?;
        }
        let cmd = posture_command(&posture, &q0, 0, &state);
        sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    println!(
        "wrote {} ({} frames, {:.1} s of robot time, pelvis z {:.3} m at the end) in {:.1} s ({:.0} ms rendering per frame)",
        a.out.display(),
        gif.frames(),
        a.seconds,
        state.privileged.base_pos[2],
        t0.elapsed().as_secs_f64(),
        render_s * 1e3 / gif.frames().max(1) as f64
    );
    Ok(())
}
