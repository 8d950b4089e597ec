//! Diagnostic: where the PD targets of the composite teacher and of DAJI-Act cross the URDF
//! joint limits on one behaviour. DAJI-Act drives the lockstep sim with E_ref latents (seed 0,
//! no pushes, 20 s); the teacher labels the same states, told the executed command. Prints,
//! per arm joint, the mean scripted pose, teacher target, student target (after the safety
//! layer) and measured position from t = 2 s, with the joint's limits, and for every joint
//! the ticks on which each target lay past a limit. The T-pose's shoulder roll needs targets
//! up to 0.21 rad past its limit to hold the pose against gravity (see the Act node's
//! `limit_overshoot`).
//!   cargo run --release -p daji-offline --example target_limits -- [MODEL] [BEHAVIOUR]
use std::path::Path;
use std::sync::Arc;

use daji_control::act::{ActController, ActParams};
use daji_control::controller::Controller;
use daji_msgs::NUM_JOINTS;
use daji_offline::teacher::{
    behaviour, CompositeTeacher, ReferenceAct, Script, ARM_JOINTS, ARM_START,
};
use daji_offline::train::act::{act_params, ActTrainConfig};
use daji_sim::{G1Sim, SimConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let model = args.get(1).map_or("models/daji-act-g1", String::as_str);
    let name = args.get(2).map_or("t_pose", String::as_str);
    let base = Path::new(".");
    let cfg = ActTrainConfig::default();
    let sim_cfg = cfg.sim();
    let probe = G1Sim::new(&sim_cfg, base)?;
    let mut exec = CompositeTeacher::load(&cfg.walker, &probe)?;
    drop(probe);
    // The student as the collection runs it, with the node's deployed safety band.
    let deployed = ActParams::new(model.into()).limit_overshoot;
    let act = ActController::load(
        ActParams {
            limit_overshoot: deployed,
            ..act_params(Path::new(model), &cfg)
        },
        base,
    )?;
    let urdf = std::fs::read_to_string(base.join(&cfg.urdf))?;
    let limits = daji_control::kinematics::joint_limits(&urdf).map_err(anyhow::Error::msg)?;
    let mut student = ReferenceAct::new(act);
    let b = behaviour(name).ok_or_else(|| anyhow::anyhow!("no behaviour {name}"))?;
    let ticks = 1000;
    let reference = Arc::new(exec.reference(Script::constant(b), ticks));
    let mut sim = G1Sim::new(
        &SimConfig {
            seed: 0,
            ..sim_cfg.clone()
        },
        base,
    )?;
    Controller::reset(&mut exec);
    exec.follow(Arc::clone(&reference));
    student.follow(&reference)?;
    let mut state = sim.state();
    // Arm means from t = 2 s: scripted pose, teacher, student, measured.
    let mut means = [[0f64; 4]; ARM_JOINTS];
    let mut n_mean = 0usize;
    // Every joint: (ticks past a limit, largest distance past it), teacher then student.
    let mut past = [[(0usize, 0f32); 2]; NUM_JOINTS];
    let beyond = |j: usize, q: f32| (q - limits[j].1).max(limits[j].0 - q);
    for k in 0..ticks {
        exec.step(&state).map_err(anyhow::Error::msg)?;
        let cmd = student.step(&state).map_err(anyhow::Error::msg)?;
        for (j, p) in past.iter_mut().enumerate() {
            for (w, q) in [exec.targets[j], cmd.motors[j].q].into_iter().enumerate() {
                let o = beyond(j, q);
                if o > 0.0 {
                    p[w] = (p[w].0 + 1, p[w].1.max(o));
                }
            }
        }
        if k >= 100 {
            let pose = reference.arms[k.min(reference.arms.len() - 1)];
            for (i, m) in means.iter_mut().enumerate() {
                let j = ARM_START + i;
                let v = [pose[i], exec.targets[j], cmd.motors[j].q, state.joints.q[j]];
                for (a, x) in m.iter_mut().zip(v) {
                    *a += x as f64;
                }
            }
            n_mean += 1;
        }
        exec.executed(&cmd);
        sim.tick(Some(&cmd), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    println!("{name}: arm joints, means from t = 2 s (rad)");
    println!("joint  script  teacher  student  measured  URDF limits");
    for (i, m) in means.iter().enumerate() {
        let j = ARM_START + i;
        let m = m.map(|v| v / n_mean.max(1) as f64);
        println!(
            "{j:>5} {:>7.3} {:>8.3} {:>8.3} {:>9.3}  [{:.3}, {:.3}]",
            m[0], m[1], m[2], m[3], limits[j].0, limits[j].1
        );
    }
    println!("targets past a URDF limit ({ticks} ticks): joint, ticks and largest distance (rad)");
    for (j, p) in past.iter().enumerate() {
        if p[0].0 + p[1].0 > 0 {
            println!(
                "{j:>5}  teacher {:>4} {:.3}  student {:>4} {:.3}",
                p[0].0, p[0].1, p[1].0, p[1].1
            );
        }
    }
    Ok(())
}
