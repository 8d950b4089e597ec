//! Collection: worker threads roll the student out on their own MuJoCo G1 while the frozen
//! composite teacher labels every visited state.

use std::path::Path;
use std::sync::Arc;

use daji_sim::{G1Sim, PushConfig, SimConfig};
use serde::{Deserialize, Serialize};

use super::config::act_params;
use super::config::ActTrainConfig;
use super::config::ACTION_CLIP;
use super::config::ROW;
use crate::eval::FallCriteria;
use crate::teacher::{CompositeTeacher, ReferenceAct, Script, REF_DIM};
use crate::train::derive_seed;
use daji_control::act::ActController;
use daji_control::controller::Controller;

/// What one iteration's collection saw.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct CollectStats {
    pub episodes: u64,
    pub falls: u64,
    pub ticks: u64,
    /// Ticks the teacher's command was executed.
    pub teacher_ticks: u64,
}

impl CollectStats {
    pub(super) fn add(&mut self, o: &CollectStats) {
        self.episodes += o.episodes;
        self.falls += o.falls;
        self.ticks += o.ticks;
        self.teacher_ticks += o.teacher_ticks;
    }

    /// Share of the rollouts that stayed up, % (0 with none).
    pub(super) fn success_pct(&self) -> f64 {
        if self.episodes > 0 {
            100.0 * (self.episodes - self.falls) as f64 / self.episodes as f64
        } else {
            0.0
        }
    }
}

/// Collects `ticks` control ticks of episodes `first..` with the student at `model`.
#[allow(clippy::too_many_arguments)]
pub(super) fn collect(
    cfg: &ActTrainConfig,
    model: &Path,
    iteration: u64,
    worker: u64,
    ticks: u64,
    beta: f64,
    rows: &mut Vec<f32>,
) -> anyhow::Result<CollectStats> {
    let base = Path::new(".");
    let mut sim_cfg = cfg.sim();
    sim_cfg.push = (cfg.push_velocity > 0.0).then_some(PushConfig {
        interval_s: cfg.push_interval_s,
        max_velocity: cfg.push_velocity,
    });
    let probe = G1Sim::new(&sim_cfg, base)?;
    let mut teacher = CompositeTeacher::load_with(&cfg.walker, cfg.sidestep.as_ref(), &probe)?;
    drop(probe);
    let act = ActController::load(act_params(model, cfg), base)?;
    let mut student = ReferenceAct::new(act);
    let dt = 1.0 / teacher.walker.spec.control_hz;
    let ep_ticks = (cfg.episode_s / dt).round() as usize;
    let fall = FallCriteria::default();
    let mut stats = CollectStats::default();
    let mut o_ref = vec![0.0f32; REF_DIM];
    let mut e = 0u64;
    while stats.ticks < ticks {
        let ep_seed = derive_seed(cfg.seed, 1 + iteration * 64 + worker, e);
        e += 1;
        let mut rng = daji_msgs::Rng::new(ep_seed);
        let script = Script::random_with(
            &mut rng,
            cfg.episode_s,
            cfg.long_segments,
            cfg.gesture_weight,
        );
        let reference = Arc::new(teacher.reference(script, ep_ticks));
        let mut sim = G1Sim::new(
            &SimConfig {
                seed: ep_seed,
                ..sim_cfg.clone()
            },
            base,
        )?;
        Controller::reset(&mut teacher);
        teacher.follow(Arc::clone(&reference));
        student.follow(&reference)?;
        stats.episodes += 1;
        let mut state = sim.state();
        for k in 0..ep_ticks {
            let tcmd = teacher.step(&state).map_err(anyhow::Error::msg)?;
            let scmd = student.step(&state).map_err(anyhow::Error::msg)?;
            let label = student.act.targets_to_action(&teacher.targets);
            reference.o_ref(k, &mut o_ref);
            rows.extend_from_slice(student.act.observation());
            rows.extend_from_slice(&o_ref);
            rows.extend(label.iter().map(|v| v.clamp(-ACTION_CLIP, ACTION_CLIP)));
            stats.ticks += 1;
            let cmd = if beta > 0.0 && rng.uniform() < beta {
                student.act.executed_instead(&label, &tcmd);
                stats.teacher_ticks += 1;
                tcmd
            } else {
                scmd
            };
            if cfg.teacher_sees_executed {
                teacher.executed(&cmd);
            }
            sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
            state = sim.state();
            if fall.fallen(&state) {
                stats.falls += 1;
                break;
            }
        }
    }
    Ok(stats)
}

/// Collects `ticks` ticks over `cfg.workers` threads: one result per worker, in worker order
/// (so a run is reproducible).
pub(super) fn collect_parallel(
    cfg: &ActTrainConfig,
    model: &Path,
    iteration: u64,
    ticks: u64,
    beta: f64,
) -> Vec<anyhow::Result<(Vec<f32>, CollectStats)>> {
    let per = ticks.div_ceil(cfg.workers as u64);
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..cfg.workers as u64)
            .map(|w| {
                s.spawn(move || {
                    let mut rows = Vec::with_capacity(per as usize * ROW);
                    let st = collect(cfg, model, iteration, w, per, beta, &mut rows)?;
                    Ok((rows, st))
                })
            })
            .collect();
        hs.into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a worker panicked")))
            })
            .collect()
    })
}
