//! Diagnostic: how much the composite teacher's labels on student-driven states depend on the
//! teacher's own (unexecuted) last-action history. DAJI-Act drives the lockstep sim with E_ref
//! latents, as in `daji train act`'s collection; two teachers label every visited state, one
//! with its own history (what the shipped model was trained on), one told the executed command
//! each tick (`CompositeTeacher::executed`). Prints, per behaviour, the mean |Δ| of the leg and
//! waist targets (rad) between the two labels and between the student and each label.
//!   cargo run --release -p daji-offline --example teacher_history -- [MODEL] [SEEDS] [BEHAVIOUR…]
use std::path::Path;
use std::sync::Arc;

use daji_control::act::ActController;
use daji_control::controller::Controller;
use daji_offline::eval::FallCriteria;
use daji_offline::teacher::{behaviour, CompositeTeacher, ReferenceAct, Script, ARM_START};
use daji_offline::train::act::{act_params, ActTrainConfig};
use daji_sim::{G1Sim, PushConfig, SimConfig};

fn mean_abs(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() as f64)
        .sum::<f64>()
        / a.len() as f64
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let model = args.get(1).map_or("models/daji-act-g1", String::as_str);
    let seeds: u64 = args.get(2).map_or(2, |s| s.parse().expect("SEEDS"));
    let names: Vec<&str> = if args.len() > 3 {
        args[3..].iter().map(String::as_str).collect()
    } else {
        vec![
            "stand",
            "walk_forward",
            "raise_arms",
            "clap",
            "t_pose",
            "wave_right",
        ]
    };
    let base = Path::new(".");
    // The sim, pushes, walker and URDF of `daji train act`'s collection.
    let cfg = ActTrainConfig::default();
    let sim_cfg = SimConfig {
        push: Some(PushConfig {
            interval_s: cfg.push_interval_s,
            max_velocity: cfg.push_velocity,
        }),
        ..cfg.sim()
    };
    let probe = G1Sim::new(&sim_cfg, base)?;
    let mut own = CompositeTeacher::load(&cfg.walker, &probe)?;
    let mut exec = CompositeTeacher::load(&cfg.walker, &probe)?;
    drop(probe);
    // The student as the collection runs it (its seed, lockstep, its safety band).
    let act = ActController::load(act_params(Path::new(model), &cfg), base)?;
    let mut student = ReferenceAct::new(act);
    let ticks = 1000;
    let fall = FallCriteria::default();
    println!("behaviour        ticks falls  |own−exec|  |student−own|  |student−exec|  (rad, legs+waist)");
    for name in names {
        let b = behaviour(name).ok_or_else(|| anyhow::anyhow!("no behaviour {name}"))?;
        let (mut n, mut falls) = (0usize, 0usize);
        let (mut d_oe, mut d_so, mut d_se) = (0.0, 0.0, 0.0);
        for seed in 0..seeds {
            let reference = Arc::new(own.reference(Script::constant(b), ticks));
            let mut sim = G1Sim::new(
                &SimConfig {
                    seed,
                    ..sim_cfg.clone()
                },
                base,
            )?;
            for t in [&mut own, &mut exec] {
                Controller::reset(t);
                t.follow(Arc::clone(&reference));
            }
            student.follow(&reference)?;
            let mut state = sim.state();
            for _ in 0..ticks {
                own.step(&state).map_err(anyhow::Error::msg)?;
                exec.step(&state).map_err(anyhow::Error::msg)?;
                let cmd = student.step(&state).map_err(anyhow::Error::msg)?;
                let s = cmd.motors.map(|m| m.q);
                d_oe += mean_abs(&own.targets[..ARM_START], &exec.targets[..ARM_START]);
                d_so += mean_abs(&s[..ARM_START], &own.targets[..ARM_START]);
                d_se += mean_abs(&s[..ARM_START], &exec.targets[..ARM_START]);
                n += 1;
                exec.executed(&cmd);
                sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
                state = sim.state();
                if fall.fallen(&state) {
                    falls += 1;
                    break;
                }
            }
        }
        let n = n.max(1) as f64;
        println!(
            "{name:<16} {:>5} {falls:>5}  {:>10.4}  {:>13.4}  {:>14.4}",
            n,
            d_oe / n,
            d_so / n,
            d_se / n
        );
    }
    Ok(())
}
