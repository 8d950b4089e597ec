//! `renderer`: draws what the robot did — renders `RobotState`s offscreen into an animated GIF
//! (and optionally one PNG per frame), plus a PNG of the last state when it stops.
//!
//! It poses the model of the graph's sim node (`params.sim_node`) from each state, so it
//! shows the real run, whatever produced the states.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::{G1Model, GifWriter, Renderer};
use daji_msgs::RobotState;
use daji_runtime::node::NodeContext;
use daji_runtime::transport::{topics, Subscriber};
use serde::Deserialize;

use daji_runtime::kind::{NodeKind, ParamError};
use daji_runtime::runner::{node_kind, Node, Step, Trigger};
use daji_runtime::wiring::Port;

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

pub const RENDERER: NodeKind = node_kind::<RenderNode>(
    "renderer",
    "renders RobotState offscreen to a GIF and PNGs (EGL)",
);

pub struct RenderNode {
    p: RendererParams,
    renderer: Renderer,
    gif: GifWriter,
    gif_path: PathBuf,
    frame_ns: u64,
    next_ns: u64,
    last: Option<RobotState>,
}

impl RenderNode {
    fn draw(&mut self, s: &RobotState) -> anyhow::Result<()> {
        let frame = self.gif.frames();
        let rgb = self.renderer.render(s)?.to_vec();
        self.gif.add(&rgb)?;
        if self.p.png_frames {
            let png = self.p.out_dir.join(format!("frame_{frame:05}.png"));
            self.renderer.save_png(s, &png)?;
        }
        Ok(())
    }
}

impl Node for RenderNode {
    type Params = RendererParams;
    type Ports = Subscriber<RobotState>;

    fn ports(_: &RendererParams) -> Vec<Port> {
        vec![Port::input::<RobotState>("state", topics::ROBOT_STATE)]
    }

    fn check(p: &RendererParams, _: &Path) -> Result<(), ParamError> {
        if !(p.fps.is_finite() && p.fps > 0.0 && p.fps <= 50.0) {
            let found = format!("expected 0 < fps ≤ 50, found {}", p.fps);
            return Err(ParamError::new("fps", found));
        }
        if !(16..=640).contains(&p.width) || !(16..=480).contains(&p.height) {
            let found = format!(
                "expected 16..=640 × 16..=480 pixels, found {}×{}",
                p.width, p.height
            );
            return Err(ParamError::new("width", found));
        }
        Ok(())
    }

    fn setup(p: RendererParams, ctx: &mut NodeContext) -> anyhow::Result<(Self, Self::Ports)> {
        let cfg = crate::node::graph_sim_config(&ctx.graph, Some(&p.sim_node))?;
        let g1 = G1Model::load(&cfg, Path::new("."))?;
        let renderer = Renderer::new(
            Arc::new(g1.model),
            g1.map,
            p.width,
            p.height,
            cfg.initial_height,
        )?;
        std::fs::create_dir_all(&p.out_dir)
            .map_err(|e| anyhow::anyhow!("{}: {e}", p.out_dir.display()))?;
        let gif_path = p.out_dir.join("run.gif");
        let gif = GifWriter::create(&gif_path, p.width, p.height, p.fps)?;
        let sub = ctx.input::<RobotState>("state")?;
        let node = RenderNode {
            frame_ns: (1e9 / p.fps) as u64,
            p,
            renderer,
            gif,
            gif_path,
            next_ns: 0,
            last: None,
        };
        Ok((node, sub))
    }

    fn trigger<'p>(&self, sub: &'p Self::Ports) -> Trigger<'p> {
        Trigger::on(vec![sub])
    }

    fn step(&mut self, sub: &Self::Ports, _: &mut Step) -> anyhow::Result<()> {
        while let Ok(Some(s)) = sub.receive() {
            let s = *s;
            if s.robot_time_ns < self.next_ns.saturating_sub(self.frame_ns) {
                self.next_ns = 0; // the robot was reset
            }
            self.last = Some(s);
            if s.robot_time_ns >= self.next_ns {
                self.next_ns = s.robot_time_ns + self.frame_ns;
                self.draw(&s)?;
            }
        }
        Ok(())
    }

    /// The last state as a PNG beside the GIF.
    fn stop(&mut self, _: &Self::Ports, _: &mut NodeContext) -> anyhow::Result<()> {
        let last_png = self.p.out_dir.join("last.png");
        if let Some(s) = self.last {
            self.renderer.save_png(&s, &last_png)?;
        }
        log::info!(
            "wrote {} frames to {} and the last state to {}",
            self.gif.frames(),
            self.gif_path.display(),
            last_png.display()
        );
        Ok(())
    }
}
