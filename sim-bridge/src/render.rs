//! Offscreen rendering of the G1 from any `RobotState` (EGL; Mesa's llvmpipe works without a
//! GPU), to PNG files and animated GIFs, so a person can see what the robot did.

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::Arc;

use daji_msgs::{RobotState, NUM_JOINTS};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;

use crate::model::JointMap;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error(
        "offscreen rendering failed: {0} (needs EGL: Debian packages libegl1 and libegl-mesa0)"
    )]
    Renderer(String),
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

/// Renders the model posed by robot states.
pub struct Renderer {
    data: MjData<Arc<MjModel>>,
    renderer: MjRenderer,
    map: JointMap,
    width: usize,
    height: usize,
    initial_height: f64,
}

impl Renderer {
    /// A renderer of `width`×`height` (at most the model's offscreen buffer, 640×480 by default)
    /// whose camera follows the pelvis.
    pub fn new(
        model: Arc<MjModel>,
        map: JointMap,
        width: usize,
        height: usize,
        initial_height: f64,
    ) -> Result<Self, RenderError> {
        let mut camera = MjvCamera::new_tracking(map.pelvis_body);
        camera.distance = 3.0;
        camera.elevation = -15.0;
        camera.azimuth = 135.0;
        camera.lookat[2] = 0.6;
        let renderer = MjRenderer::builder()
            .width(width as u32)
            .height(height as u32)
            .rgb(true)
            .depth(false)
            .camera(camera)
            .build(&model)
            .map_err(|e| RenderError::Renderer(e.to_string()))?;
        let data = MjData::new(model);
        Ok(Self {
            data,
            renderer,
            map,
            width,
            height,
            initial_height,
        })
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Poses the model as `state` says (the ground-truth base pose when the state carries one,
    /// else the pelvis at its initial height) and renders it. Returns RGB rows, top first.
    pub fn render(&mut self, state: &RobotState) -> Result<&[u8], RenderError> {
        {
            let (b, p) = (self.map.base_qpos, &state.privileged);
            let q = self.data.qpos_mut();
            if p.valid == 1 {
                for k in 0..3 {
                    q[b + k] = p.base_pos[k] as f64;
                }
                for k in 0..4 {
                    q[b + 3 + k] = p.base_quat_wxyz[k] as f64;
                }
            } else {
                q[b..b + 3].copy_from_slice(&[0.0, 0.0, self.initial_height]);
                for k in 0..4 {
                    q[b + 3 + k] = state.imu.quat_wxyz[k] as f64;
                }
            }
            for i in 0..NUM_JOINTS {
                q[self.map.qpos[i]] = state.joints.q[i] as f64;
            }
        }
        self.data.forward();
        self.renderer
            .sync_data(&mut self.data)
            .map_err(|e| RenderError::Renderer(e.to_string()))?;
        self.renderer
            .render()
            .map_err(|e| RenderError::Renderer(e.to_string()))?;
        self.renderer
            .rgb_flat()
            .ok_or_else(|| RenderError::Renderer("no RGB buffer".into()))
    }

    /// Renders `state` and writes it as a PNG.
    pub fn save_png(&mut self, state: &RobotState, path: &Path) -> Result<(), RenderError> {
        self.render(state)?;
        self.renderer.save_rgb(path).map_err(|e| RenderError::File {
            path: path.display().to_string(),
            message: e.to_string(),
        })
    }
}

/// Writes an animated GIF frame by frame (each frame quantized to its own 256-colour palette).
pub struct GifWriter {
    encoder: gif::Encoder<BufWriter<File>>,
    width: u16,
    height: u16,
    delay_cs: u16,
    frames: usize,
}

impl GifWriter {
    pub fn create(path: &Path, width: usize, height: usize, fps: f64) -> Result<Self, RenderError> {
        let ferr = |m: String| RenderError::File {
            path: path.display().to_string(),
            message: m,
        };
        let file = File::create(path).map_err(|e| ferr(e.to_string()))?;
        let mut encoder = gif::Encoder::new(BufWriter::new(file), width as u16, height as u16, &[])
            .map_err(|e| ferr(e.to_string()))?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(|e| ferr(e.to_string()))?;
        Ok(Self {
            encoder,
            width: width as u16,
            height: height as u16,
            delay_cs: (100.0 / fps).round().max(1.0) as u16,
            frames: 0,
        })
    }

    /// Adds one RGB frame (rows top first, `width`×`height`×3 bytes).
    pub fn add(&mut self, rgb: &[u8]) -> Result<(), RenderError> {
        let mut frame = gif::Frame::from_rgb_speed(self.width, self.height, rgb, 20);
        frame.delay = self.delay_cs;
        self.encoder
            .write_frame(&frame)
            .map_err(|e| RenderError::File {
                path: "gif".into(),
                message: e.to_string(),
            })?;
        self.frames += 1;
        Ok(())
    }

    pub fn frames(&self) -> usize {
        self.frames
    }
}
