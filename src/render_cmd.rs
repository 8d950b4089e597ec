//! `daji render`: pictures of the simulated G1 without running a graph — a PNG of the initial
//! pose, a GIF of a deterministic in-process lockstep run under the posture controller, or a
//! GIF of a recorded run (`--bag`: the bag's robot states, posed in MuJoCo).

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
    /// Render a recorded run: the robot states of this bag (a folder or one .mcap file); a GIF,
    /// or with `--out x.png` the state at `--from`.
    #[arg(long)]
    pub bag: Option<PathBuf>,
    /// With --bag: skip this many seconds of robot time from the bag's first state.
    #[arg(long, default_value_t = 0.0)]
    pub from: f64,
    /// GIF: seconds of robot time (default 3; with --bag, the whole recording).
    #[arg(long)]
    pub seconds: Option<f64>,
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
    if let Some(bag) = &a.bag {
        return render_bag(a, bag, &mut renderer, is_gif);
    }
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
    let seconds = a.seconds.unwrap_or(3.0);
    anyhow::ensure!(
        seconds > 0.0 && a.fps > 0.0 && a.fps <= 50.0,
        "--seconds > 0 and 0 < --fps ≤ 50"
    );
    let mut gif = GifWriter::create(&a.out, a.width, a.height, a.fps)?;
    let posture = PostureParams::default();
    let mut state = sim.state();
    let q0 = state.joints.q;
    let dt = cfg.physics_dt * cfg.decimation as f64;
    let ticks = (seconds / dt).round() as u64;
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
        seconds,
        state.privileged.base_pos[2],
        t0.elapsed().as_secs_f64(),
        render_s * 1e3 / gif.frames().max(1) as f64
    );
    Ok(())
}

/// A GIF of the robot states recorded in `bag`, one frame per 1/fps of robot time; or a PNG
/// of the first state from `--from` on.
fn render_bag(
    a: &RenderArgs,
    bag: &Path,
    renderer: &mut Renderer,
    is_gif: bool,
) -> anyhow::Result<()> {
    use daji_msgs::ros::RobotStateMsg;
    use daji_recorder::bag::{self as bagfmt, reader};
    anyhow::ensure!(
        a.fps > 0.0 && a.fps <= 50.0 && a.from >= 0.0 && a.seconds.is_none_or(|s| s > 0.0),
        "0 < --fps ≤ 50, --from ≥ 0, --seconds > 0"
    );
    let topic = bagfmt::CHANNELS[bagfmt::channel_by_daji_topic(
        daji_runtime::transport::topics::ROBOT_STATE,
    )
    .expect("table")]
    .ros_topic;
    let t0 = Instant::now();
    let mut states = Vec::new();
    for m in reader::messages(bag)?.iter().filter(|m| m.topic == topic) {
        let s = daji_msgs::RobotState::from_ros(&bagfmt::from_cdr::<RobotStateMsg>(&m.data)?)?;
        states.push(s);
    }
    anyhow::ensure!(
        !states.is_empty(),
        "{}: no {topic} messages (record the robot_state topic)",
        bag.display()
    );
    states.sort_by_key(|s| s.robot_time_ns);
    let start = states[0].robot_time_ns + (a.from * 1e9) as u64;
    let end = a
        .seconds
        .map_or(u64::MAX, |s| start.saturating_add((s * 1e9) as u64));
    let step = (1e9 / a.fps) as u64;
    let no_state = || {
        anyhow::anyhow!(
            "{}: no robot state after --from {} s (the bag holds {:.1} s)",
            bag.display(),
            a.from,
            (states[states.len() - 1].robot_time_ns - states[0].robot_time_ns) as f64 / 1e9
        )
    };
    if !is_gif {
        let s = states
            .iter()
            .find(|s| s.robot_time_ns >= start)
            .ok_or_else(no_state)?;
        renderer.save_png(s, &a.out)?;
        println!(
            "wrote {} (robot time {:.2} s, pelvis z {:.3} m)",
            a.out.display(),
            s.robot_time_ns as f64 / 1e9,
            s.privileged.base_pos[2]
        );
        return Ok(());
    }
    let mut gif = GifWriter::create(&a.out, a.width, a.height, a.fps)?;
    let mut next = start;
    let mut last = None;
    for s in states
        .iter()
        .filter(|s| s.robot_time_ns >= start && s.robot_time_ns <= end)
    {
        if s.robot_time_ns >= next {
            gif.add(renderer.render(s)?)?;
            next = s.robot_time_ns + step - (s.robot_time_ns - next) % step;
            last = Some(s);
        }
    }
    let last = last.ok_or_else(no_state)?;
    println!(
        "wrote {} ({} frames of {} recorded states, robot time {:.1}–{:.1} s, pelvis z {:.3} m at the end) in {:.1} s",
        a.out.display(),
        gif.frames(),
        states.len(),
        start as f64 / 1e9,
        last.robot_time_ns as f64 / 1e9,
        last.privileged.base_pos[2],
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
