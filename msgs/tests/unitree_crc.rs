//! The LowCmd CRC against an independent Python implementation (struct packing + the SDK's
//! crc32_core loop), on commands with varied values.

use std::io::Write;
use std::process::{Command, Stdio};

use daji_msgs::{JointCommand, Message, MotorCommand};

fn python_crc(c: &daji_msgs::unitree::LowCmd) -> u32 {
    let json = serde_json::json!({
        "mode_pr": c.mode_pr,
        "mode_machine": c.mode_machine,
        "motor_cmd": c.motor_cmd.0.iter().map(|m| serde_json::json!({
            "mode": m.mode, "q": m.q, "dq": m.dq, "tau": m.tau, "kp": m.kp, "kd": m.kd, "reserve": m.reserve
        })).collect::<Vec<_>>(),
        "reserve": c.reserve,
    });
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
