//! The LowCmd CRC against an independent Python implementation (struct packing + the SDK's
//! crc32_core loop), on commands with varied values.

use std::io::Write;
use std::process::{Command, Stdio};

use daji_msgs::unitree::{LowState, LOWCMD_MOTORS};
use daji_msgs::{JointCommand, Message, MotorCommand};

fn python_crc(c: &daji_msgs::unitree::LowCmd) -> u32 {
    python(serde_json::json!({
        "mode_pr": c.mode_pr,
        "mode_machine": c.mode_machine,
        "motor_cmd": c.motor_cmd.0.iter().map(|m| serde_json::json!({
            "mode": m.mode, "q": m.q, "dq": m.dq, "tau": m.tau, "kp": m.kp, "kd": m.kd, "reserve": m.reserve
        })).collect::<Vec<_>>(),
        "reserve": c.reserve,
    }))
}

/// serde's own field names are the IDL's, so the struct's JSON is what the reference reads.
fn python_lowstate_crc(s: &LowState) -> u32 {
    let mut v = serde_json::to_value(s).unwrap();
    v["motor_state"] = serde_json::to_value(s.motor_state.0.to_vec()).unwrap();
    v["wireless_remote"] = serde_json::to_value(s.wireless_remote.0.to_vec()).unwrap();
    python(v)
}

fn python(json: serde_json::Value) -> u32 {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/reference/unitree_lowcmd_crc.py"
    );
    let mut p = Command::new("python3")
        .arg(script)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    p.stdin
        .take()
        .unwrap()
        .write_all(json.to_string().as_bytes())
        .unwrap();
    let out = p.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
}

#[test]
fn lowcmd_crc_matches_the_reference_implementation() {
    for seed in 0..4u32 {
        let mut j = JointCommand::zeroed();
        for (i, m) in j.motors.iter_mut().enumerate() {
            let x = (i as f32 + 1.0) * (seed as f32 + 0.37);
            *m = MotorCommand {
                q: x.sin(),
                dq: 0.1 * x.cos(),
                kp: 10.0 + x,
                kd: 0.5 + 0.01 * x,
                tau: -0.2 * x,
            };
        }
        let mut c = j.to_lowcmd(seed as u8 + 4).unwrap();
        c.mode_pr = (seed % 2) as u8;
        c.reserve = [seed, 7, 0, 0xDEAD_BEEF];
        c.crc = c.compute_crc();
        assert_eq!(c.crc, python_crc(&c), "seed {seed}");
    }
}

#[test]
fn lowstate_crc_matches_the_reference_implementation() {
    for seed in 0..4u32 {
        let f = |k: usize| ((k as f32 + 1.0) * (seed as f32 + 0.61)).sin();
        let mut s = LowState {
            version: [seed, 0x0102_0304],
            mode_pr: (seed % 2) as u8,
            mode_machine: 5 + seed as u8,
            tick: 123_456 + seed,
            ..LowState::default()
        };
        s.imu_state.quaternion = [f(0), f(1), f(2), f(3)];
        s.imu_state.gyroscope = [f(4), f(5), f(6)];
        s.imu_state.accelerometer = [f(7), f(8), 9.81];
        s.imu_state.rpy = [f(9), f(10), f(11)];
        s.imu_state.temperature = -3 - seed as i16;
        for i in 0..LOWCMD_MOTORS {
            let m = &mut s.motor_state.0[i];
            m.mode = (i % 3) as u8;
            m.q = f(20 + i);
            m.dq = f(60 + i);
            m.ddq = f(100 + i);
            m.tau_est = 3.0 * f(140 + i);
            m.temperature = [30 + i as i16, -(i as i16)];
            m.vol = 24.0 + f(180 + i);
            m.sensor = [i as u32, 0xFFFF_0000 | seed];
            m.motorstate = i as u32 * 7;
            m.reserve = [1, 2, seed, i as u32];
        }
        for (k, b) in s.wireless_remote.0.iter_mut().enumerate() {
            *b = (k as u32 * 13 + seed) as u8;
        }
        s.reserve = [9, seed, 0, 0xCAFE_F00D];
        s.crc = s.compute_crc();
        assert!(s.crc_ok());
        assert_eq!(s.crc, python_lowstate_crc(&s), "seed {seed}");
        let mut t = s;
        t.motor_state.0[34].reserve[3] ^= 1;
        assert!(!t.crc_ok(), "the last word before crc is covered");
    }
}
