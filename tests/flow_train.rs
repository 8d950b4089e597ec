//! DAJI-Flow training: `daji train flow` on a small extracted dataset (checkpoints, resume
//! bit for bit, the ablation branch), and the committed models driving the simulated G1 from
//! held-out phrasings in lockstep.

mod common;

use std::path::{Path, PathBuf};

use common::*;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("daji-flowtrain-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn run_ok(args: &[&str]) -> String {
    let out = daji().current_dir(repo()).args(args).output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "daji {}:\n{text}", args.join(" "));
    text
}

fn state(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint/state.json")).unwrap())
        .unwrap()
}

#[test]
fn train_flow_checkpoints_resumes_bit_for_bit_and_branches_the_ablation() {
    let data = tmp("data");
    let d = data.display().to_string();
    run_ok(&[
        "train",
        "extract",
        "--model",
        "models/daji-act-g1",
        "--out",
        &d,
        "--seconds",
        "3",
        "--switch-sequences",
        "1",
    ]);
    let common = [
        "train",
        "flow",
        "--data",
        &d,
        "--batch",
        "4",
        "--sc-batch",
        "2",
        "--sc-depth",
        "2",
        "--checkpoint-every",
        "2",
    ];
    // Straight through 6 steps (self-conditioning from step 3 on).
    let a = tmp("a");
    let mut args = common.to_vec();
    let a_s = a.display().to_string();
    args.extend(["--out", &a_s, "--steps", "6"]);
    let log = run_ok(&args);
    assert!(log.contains("step      6/6"), "{log}");
    assert!(a
        .join("checkpoint/before-self-conditioning/state.json")
        .exists());
    let csv = std::fs::read_to_string(a.join("train_log.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(
        rows.len(),
        4,
        "checkpoints at 2, 3 (snapshot), 4, 6:\n{csv}"
    );
    let last: Vec<&str> = rows[3].split(',').collect();
    assert_ne!(last[2], "NaN", "steps 4–6 are self-conditioned: {csv}");
    // Stopped after 4 steps, then resumed: the same weights bit for bit.
    let b = tmp("b");
    let b_s = b.display().to_string();
    let mut args = common.to_vec();
    args.extend(["--out", &b_s, "--steps", "6", "--stop-after", "4"]);
    let log = run_ok(&args);
    assert!(log.contains("stopped after step 4 of 6"), "{log}");
    assert_eq!(state(&b)["done"], 4);
    assert!(
        !b.join("manifest.toml").exists(),
        "no model before the last step"
    );
    run_ok(&["train", "flow", "--out", &b_s, "--resume"]);
    let wa = std::fs::read(a.join("checkpoint/weights.safetensors")).unwrap();
    let wb = std::fs::read(b.join("checkpoint/weights.safetensors")).unwrap();
    assert!(wa == wb, "a resumed run differs from a straight one");
    // The ablation branch: steps 4–6 again, without self-conditioning.
    let c = tmp("c");
    let c_s = c.display().to_string();
    let snap = a
        .join("checkpoint/before-self-conditioning")
        .display()
        .to_string();
    run_ok(&[
        "train",
        "flow",
        "--out",
        &c_s,
        "--branch-from",
        &snap,
        "--no-self-conditioning",
    ]);
    let sc = state(&c);
    assert_eq!(sc["done"], 6);
    assert_eq!(sc["config"]["self_conditioning"], false);
    let csv = std::fs::read_to_string(c.join("train_log.csv")).unwrap();
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.split(',').nth(2) == Some("NaN")),
        "no self-conditioned step in the ablation:\n{csv}"
    );
    let wc = std::fs::read(c.join("checkpoint/weights.safetensors")).unwrap();
    assert!(
        wc != wa,
        "the branch trained differently from the self-conditioned run"
    );
    // Every output is a loadable trained model.
    for dir in [&a, &b, &c] {
        let m = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
        assert!(m.contains("trained = true"), "{m}");
    }
    run_ok(&["flow", "info", &a_s]);
    for p in [data, a, b, c] {
        let _ = std::fs::remove_dir_all(p);
    }
}

fn eval(args: &[&str]) -> serde_json::Value {
    let f = tmp("eval").with_extension("json");
    let fs = f.display().to_string();
    let mut a = args.to_vec();
    a.extend(["--json", &fs]);
    run_ok(&a);
    let v = serde_json::from_str(&std::fs::read_to_string(&f).unwrap()).unwrap();
    let _ = std::fs::remove_file(&f);
    v
}

/// The committed models on held-out phrasings (never seen in training), in lockstep: the robot
/// stays up, walks forward when told to and raises its arms when told to. The thresholds are
/// far below what REPORT.md measures (0.26–0.34 m/s; hand correlation 0.70–0.94), because
/// the model follows instructions only partly.
#[test]
fn committed_flow_and_act_follow_held_out_phrasings() {
    let v = eval(&[
        "eval",
        "configs/g1_daji_lockstep.toml",
        "--behaviours",
        "walk_forward,raise_arms",
        "--seeds",
        "1",
        "--seconds",
        "10",
    ]);
    assert!(
        v["controller"].as_str().unwrap().contains("held-out"),
        "{}",
        v["controller"]
    );
    let get = |name: &str| {
        v["summary"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["scenario"] == name)
            .unwrap_or_else(|| panic!("no {name}"))
            .clone()
    };
    for name in ["walk_forward", "raise_arms"] {
        assert_eq!(get(name)["success_pct"], 100.0, "{name}: {}", get(name));
    }
    let fwd = get("walk_forward")["achieved"][0].as_f64().unwrap();
    assert!(fwd > 0.15, "walks forward at {fwd} m/s");
    let still = get("raise_arms")["achieved"][0].as_f64().unwrap();
    assert!(
        still.abs() < 0.15,
        "stands while raising the arms ({still} m/s)"
    );
    let r = get("raise_arms")["hand_correlation"].as_f64().unwrap();
    assert!(r > 0.5, "raises the arms (hand correlation {r})");
}
