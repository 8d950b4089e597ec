//! The simulated G1 against the real MuJoCo model shipped in robots/g1.

use std::path::{Path, PathBuf};

use daji_msgs::g1::{G1_STAND_Q, G1_STIFF_KD, G1_STIFF_KP};
use daji_msgs::{CommandMode, JointCommand, Message, MotorCommand, JOINT_NAMES, NUM_JOINTS};
use daji_sim::{AppliedMode, G1Sim, SimConfig};

fn base() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Stiff standing gains measured to hold the G1 up (see robots/g1/SOURCE.md).
pub fn stand_command(tick: u64) -> JointCommand {
    let mut c = JointCommand::zeroed();
    c.state_tick = tick;
    for (i, m) in c.motors.iter_mut().enumerate() {
        *m = MotorCommand {
            q: G1_STAND_Q[i] as f32,
            dq: 0.0,
            kp: G1_STIFF_KP[i] as f32,
            kd: G1_STIFF_KD[i] as f32,
            tau: 0.0,
        };
    }
    c
}

fn run_standing(seconds: f64) -> (G1Sim, Vec<daji_msgs::RobotState>) {
    let mut sim = G1Sim::new(&SimConfig::default(), &base()).unwrap();
    let ticks = (seconds * 50.0) as u64;
    let mut states = vec![sim.state()];
    for k in 0..ticks {
        let c = stand_command(k);
        let t = (sim.sim_time() * 1e9) as u64;
        assert_eq!(sim.tick(Some(&c), t), AppliedMode::Normal);
        states.push(sim.state());
    }
    (sim, states)
}

#[test]
fn stiff_pd_holds_the_g1_standing_for_10_s_and_runs_are_bit_identical() {
    let (sim, a) = run_standing(10.0);
    assert_eq!(a.len(), 501);
    let min_z = a
        .iter()
        .map(|s| s.privileged.base_pos[2])
        .fold(f32::INFINITY, f32::min);
    assert!(min_z > 0.7, "pelvis dropped to {min_z}");
    assert!((sim.sim_time() - 10.0).abs() < 1e-9);
    assert_eq!(a[500].robot_time_ns, 10_000_000_000);
    let (_, b) = run_standing(10.0);
    for (x, y) in a.iter().zip(&b) {
        // Compare every byte of the measurement (headers are set by the publisher, not here).
        let bytes = |s: &daji_msgs::RobotState| unsafe {
            std::slice::from_raw_parts(s as *const _ as *const u8, std::mem::size_of_val(s))
                .to_vec()
        };
        assert_eq!(bytes(x), bytes(y), "tick {}", x.tick);
    }
}

#[test]
fn sensors_report_joint_state_imu_and_applied_torque() {
    let mut sim = G1Sim::new(&SimConfig::default(), &base()).unwrap();
    let s0 = sim.state();
    for (i, (q, q0)) in s0.joints.q.iter().zip(G1_STAND_Q).enumerate() {
        assert!(
            (*q as f64 - q0).abs() < 1e-6,
            "joint {i} starts at the initial pose"
        );
    }
    assert_eq!(s0.imu.quat_wxyz, [1.0, 0.0, 0.0, 0.0]);
    for k in 0..20 {
        sim.tick(Some(&stand_command(k)), 0);
    }
    let s = sim.state();
    // The torque sensor reports what the PD law applied in the last physics step.
    for i in 0..NUM_JOINTS {
        assert!(
            (s.joints.tau[i] as f64 - sim.applied_torques()[i]).abs() < 1e-3,
            "joint {i}"
        );
    }
    // Joint sensors match the model state.
    let q = sim.data().qpos();
    assert!((s.joints.q[3] as f64 - q[7 + 3]).abs() < 1e-6);
    // Standing still: the accelerometer reads gravity upwards, the quaternion is unit.
    assert!((s.imu.acc[2] - 9.81).abs() < 1.0, "acc {:?}", s.imu.acc);
    let n: f32 = s.imu.quat_wxyz.iter().map(|v| v * v).sum();
    assert!((n - 1.0).abs() < 1e-5);
    assert_eq!(s.privileged.valid, 1);
    assert!(s.is_finite());
}

#[test]
fn torque_is_clipped_to_the_motor_range() {
    let mut sim = G1Sim::new(&SimConfig::default(), &base()).unwrap();
    let mut c = stand_command(0);
    c.motors[3].q = 3.0; // far from the knee's position with kp 300 → beyond 139 N·m
    sim.tick(Some(&c), 0);
    let knee = sim.applied_torques()[3];
    assert!(knee > 0.0 && knee <= 139.0 + 1e-9, "knee torque {knee}");
    assert!(
        (knee - 139.0).abs() < 1e-9,
        "saturated at the model's ctrlrange"
    );
}

#[test]
fn no_command_within_the_timeout_means_damping() {
    let cfg = SimConfig {
        command_timeout_s: 0.1,
        damping_kd: 3.0,
        ..SimConfig::default()
    };
    let mut sim = G1Sim::new(&cfg, &base()).unwrap();
    assert_eq!(sim.tick(None, 0), AppliedMode::NoCommand, "no command yet");
    assert_eq!(
        sim.tick(Some(&stand_command(1)), 1_000_000_000),
        AppliedMode::Normal
    );
    assert_eq!(
        sim.tick(None, 1_050_000_000),
        AppliedMode::Normal,
        "within the timeout the last command holds"
    );
    assert_eq!(
        sim.tick(None, 1_150_000_000),
        AppliedMode::NoCommand,
        "timed out"
    );
    // Damping torques: τ = −kd·dq only.
    sim.tick(None, 1_200_000_000);
    let tau = sim.applied_torques();
    assert!(
        tau.iter().any(|t| t.abs() > 1e-6),
        "the joints move, so damping acts"
    );
    for (i, t) in tau.iter().enumerate() {
        let v = sim.data().qvel()[6 + i];
        assert!(
            t * v <= 1e-9,
            "damping opposes motion at joint {i}: τ {t} dq {v}"
        );
    }
}

#[test]
fn modes_hold_damping_estop_and_invalid_commands() {
    let mut sim = G1Sim::new(&SimConfig::default(), &base()).unwrap();
    for k in 0..10 {
        sim.tick(Some(&stand_command(k)), 0);
    }
    let mut hold = stand_command(10);
    hold.mode = CommandMode::Hold as u32;
    hold.motors[15].q = 1.5; // ignored: hold keeps the measured pose
    let q_before = sim.state().joints.q[15];
    for _ in 0..25 {
        assert_eq!(sim.tick(Some(&hold), 0), AppliedMode::Hold);
    }
    assert!(
        (sim.state().joints.q[15] - q_before).abs() < 0.05,
        "shoulder held where it was"
    );

    let mut bad = stand_command(11);
    bad.motors[0].kp = f32::NAN;
    assert_eq!(
        sim.tick(Some(&bad), 0),
        AppliedMode::Hold,
        "a NaN command is refused; the last valid one stays"
    );
    assert_eq!(sim.rejected_commands(), 1);

    let mut damp = stand_command(12);
    damp.mode = CommandMode::Damping as u32;
    assert_eq!(sim.tick(Some(&damp), 0), AppliedMode::Damping);

    let mut stop = stand_command(13);
    stop.mode = CommandMode::EStop as u32;
    assert_eq!(sim.tick(Some(&stop), 0), AppliedMode::EStop);
    assert_eq!(
        sim.tick(Some(&stand_command(14)), 0),
        AppliedMode::EStop,
        "e-stop is latched"
    );
    sim.reset();
    assert_eq!(
        sim.tick(Some(&stand_command(0)), 0),
        AppliedMode::Normal,
        "reset clears it"
    );
}

#[test]
fn pushes_are_seeded_and_reproducible() {
    let cfg = SimConfig {
        push: Some(daji_sim::PushConfig {
            interval_s: 0.2,
            max_velocity: 0.5,
        }),
        seed: 7,
        ..SimConfig::default()
    };
    let run = |cfg: &SimConfig| {
        let mut sim = G1Sim::new(cfg, &base()).unwrap();
        for k in 0..30 {
            sim.tick(Some(&stand_command(k)), 0);
        }
        sim.state()
    };
    let (a, b) = (run(&cfg), run(&cfg));
    assert_eq!(a.privileged.base_pos, b.privileged.base_pos);
    let unpushed = run(&SimConfig::default());
    assert_ne!(
        a.privileged.base_pos, unpushed.privileged.base_pos,
        "pushes moved the robot"
    );
    let other_seed = run(&SimConfig {
        seed: 8,
        ..cfg.clone()
    });
    assert_ne!(a.privileged.base_pos, other_seed.privileged.base_pos);
}

#[test]
fn joint_overrides_and_scaling_change_the_model() {
    let mut cfg = SimConfig::default();
    cfg.joints.insert(
        "left_knee_joint".into(),
        daji_sim::JointOverride {
            armature: Some(0.0251),
            damping: Some(0.0),
            frictionloss: Some(0.1),
            torque_limit: Some(50.0),
        },
    );
    cfg.mass_scale = 1.1;
    let sim = G1Sim::new(&cfg, &base()).unwrap();
    let m = sim.model();
    let dof = 6 + 3;
    assert_eq!(m.dof_armature()[dof], 0.0251);
    assert_eq!(m.dof_damping()[dof], 0.0);
    assert_eq!(m.dof_frictionloss()[dof], 0.1);
    let mut sim = sim;
    let mut c = stand_command(0);
    c.motors[3].q = 3.0;
    sim.tick(Some(&c), 0);
    assert!(
        (sim.applied_torques()[3] - 50.0).abs() < 1e-9,
        "torque limit override"
    );
}

/// A copy of the G1 MJCF in a temp folder (meshes linked), edited by `edit`.
fn edited_model(tag: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let src = base().join("../robots/g1");
    let dir = std::env::temp_dir().join(format!("daji-sim-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let _ = std::os::unix::fs::symlink(
        src.join("meshes").canonicalize().unwrap(),
        dir.join("meshes"),
    );
    let xml = std::fs::read_to_string(src.join("g1_29dof.xml")).unwrap();
    std::fs::write(dir.join("g1_29dof.xml"), edit(xml)).unwrap();
    std::fs::copy(src.join("scene_29dof.xml"), dir.join("scene_29dof.xml")).unwrap();
    dir.join("scene_29dof.xml")
}

fn load_err(model: &Path) -> String {
    let cfg = SimConfig {
        model: model.to_path_buf(),
        ..SimConfig::default()
    };
    match G1Sim::new(&cfg, &base()) {
        Ok(_) => panic!("{} loaded", model.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_model_path_names_the_file() {
    let e = load_err(Path::new("/nonexistent/g1.xml"));
    assert_eq!(e, "/nonexistent/g1.xml: model file not found (set params.model to a MuJoCo MJCF scene of the G1)");
}

#[test]
fn wrong_joint_count_is_refused() {
    let model = edited_model("count", |x| {
        x.lines()
            .filter(|l| !l.contains("<motor name=\"right_wrist_yaw\""))
            .collect::<Vec<_>>()
            .join("\n")
    });
    let e = load_err(&model);
    assert!(e.starts_with(&model.display().to_string()), "{e}");
    assert!(
        e.contains("the model has 28 actuators; daji's G1 needs 29"),
        "{e}"
    );
}

#[test]
fn missing_joint_is_named() {
    let model = edited_model("name", |x| {
        x.replace("\"left_knee_joint\"", "\"knee_l_joint\"")
    });
    let e = load_err(&model);
    assert!(
        e.contains("no joint named 'left_knee_joint' (daji motor 3)"),
        "{e}"
    );
}

#[test]
fn override_of_an_unknown_joint_is_named() {
    let mut cfg = SimConfig::default();
    cfg.joints
        .insert("left_kne_joint".into(), Default::default());
    let e = G1Sim::new(&cfg, &base()).err().unwrap().to_string();
    assert!(
        e.contains("params.joints names joint 'left_kne_joint', which daji's G1 does not have"),
        "{e}"
    );
    assert!(JOINT_NAMES.contains(&"left_knee_joint"));
}

#[test]
fn renders_a_png_of_the_robot_that_is_not_blank() {
    let sim = G1Sim::new(&SimConfig::default(), &base()).unwrap();
    let mut r =
        daji_sim::Renderer::new(sim.model().clone(), sim.map().clone(), 320, 240, 0.793).unwrap();
    let rgb = r.render(&sim.state()).unwrap().to_vec();
    assert_eq!(rgb.len(), 320 * 240 * 3);
    // Not one flat colour: the robot, the floor and the sky differ.
    let mean = rgb.iter().map(|&v| v as f64).sum::<f64>() / rgb.len() as f64;
    let var = rgb.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / rgb.len() as f64;
    assert!(var > 100.0, "image variance {var}");
    let distinct: std::collections::HashSet<&[u8]> = rgb.chunks(3).collect();
    assert!(distinct.len() > 50, "{} distinct colours", distinct.len());
    let out = std::env::temp_dir().join(format!("daji-render-{}.png", std::process::id()));
    r.save_png(&sim.state(), &out).unwrap();
    let png = std::fs::read(&out).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    // The robot stands in the middle of the frame: the centre column differs from the edges.
    let col = |x: usize| (0..240).map(|y| rgb[(y * 320 + x) * 3] as i64).sum::<i64>();
    assert_ne!(col(160), col(5));
}
