//! `renderer`: draws what the robot did — renders `RobotState`s offscreen into an animated GIF
//! (and optionally one PNG per frame), plus a PNG of the last state when it stops.
//!
//! It poses the model of the graph's sim node (`params.sim_node`) from each state, so it
//! shows the real run, whatever produced the states.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::{G1Model, GifWriter, Renderer};
use daji_msgs::{NodeHealth, RobotState};
use daji_runtime::config::{parse_params, ConfigError};
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{event_loop, topics};
use serde::Deserialize;

use daji_runtime::kind::NodeKind;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RendererParams {
    /// The sim node whose model (and overrides) to draw.
    pub sim_node: String,
    /// Output folder (relative to the working directory).
    pub out_dir: PathBuf,
    /// Frames per second of robot time.
    pub fps: f64,
    pub width: usize,
    pub height: usize,
    /// Also write every frame as frame_NNNNN.png.
    pub png_frames: bool,
}

impl Default for RendererParams {
    fn default() -> Self {
        Self {
            sim_node: "sim".into(),
            out_dir: PathBuf::from("renders"),
            fps: 10.0,
            width: 320,
            height: 240,
            png_frames: false,
        }
    }
}

pub const RENDERER: NodeKind = NodeKind {
    name: "renderer",
    about: "renders RobotState offscreen to a GIF and PNGs (EGL)",
    check: |f, i, p| {
        let params: RendererParams = parse_params(f, i, p)?;
        let bad = |k: &str, m: String| ConfigError {
            file: f.to_path_buf(),
            key: format!("node[{i}].params.{k}"),
            position: None,
            message: m,
        };
        if !(params.fps.is_finite() && params.fps > 0.0 && params.fps <= 50.0) {
            return Err(bad(
                "fps",
                format!("expected 0 < fps ≤ 50, found {}", params.fps),
            ));
        }
        if !(16..=640).contains(&params.width) || !(16..=480).contains(&params.height) {
            return Err(bad(
                "width",
                format!(
                    "expected 16..=640 × 16..=480 pixels, found {}×{}",
                    params.width, params.height
                ),
            ));
        }
        Ok(())
    },
    run,
};

fn run(mut ctx: NodeContext) -> anyhow::Result<()> {
    let p: RendererParams = ctx.params()?;
    let cfg = crate::node::graph_sim_config(&ctx.graph, Some(&p.sim_node))?;
    let g1 = G1Model::load(&cfg, Path::new("."))?;
    let mut renderer = Renderer::new(
        Arc::new(g1.model),
        g1.map,
        p.width,
        p.height,
        cfg.initial_height,
    )?;
    std::fs::create_dir_all(&p.out_dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", p.out_dir.display()))?;
    let gif_path = p.out_dir.join("run.gif");
    let mut gif = GifWriter::create(&gif_path, p.width, p.height, p.fps)?;
    let sub = ctx
        .transport
        .subscriber::<RobotState>(topics::ROBOT_STATE)?;
    ctx.ready();
    let frame_ns = (1e9 / p.fps) as u64;
    let mut next_ns = 0u64;
    let mut last: Option<RobotState> = None;
    let mut failure = None;
    event_loop(&[sub.listener()], Duration::from_millis(100), |_| {
        while let Ok(Some(s)) = sub.receive() {
            let s = *s;
            if s.robot_time_ns < next_ns.saturating_sub(frame_ns) {
                next_ns = 0; // the robot was reset
            }
            last = Some(s);
            if s.robot_time_ns >= next_ns {
                next_ns = s.robot_time_ns + frame_ns;
                let t0 = daji_runtime::executor::monotonic_ns();
                let frame = gif.frames();
                let r = renderer
                    .render(&s)
                    .map(|rgb| rgb.to_vec())
                    .map_err(anyhow::Error::from)
                    .and_then(|rgb| {
                        gif.add(&rgb)?;
                        if p.png_frames {
                            renderer
                                .save_png(&s, &p.out_dir.join(format!("frame_{frame:05}.png")))?;
                        }
                        Ok(())
                    });
                if let Err(e) = r {
                    failure = Some(e);
                    return ControlFlow::Break(());
                }
                ctx.telemetry
                    .record_compute(daji_runtime::executor::monotonic_ns() - t0);
            }
        }
        ctx.keep_running()
    })?;
    if let Some(s) = last {
        renderer.save_png(&s, &p.out_dir.join("last.png"))?;
    }
    log::info!(
        "wrote {} frames to {} and the last state to {}",
        gif.frames(),
        gif_path.display(),
        p.out_dir.join("last.png").display()
    );
    ctx.telemetry.set_health(NodeHealth::Stopping, "stopped");
    match failure {
        Some(e) => Err(e),
        None => Ok(()),
    }
}
