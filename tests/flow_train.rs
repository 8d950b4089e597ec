//! DAJI-Flow training: `daji train flow` on a small extracted dataset (checkpoints, resume
//! bit for bit, the ablation branch), and the committed models driving the simulated G1 from
//! held-out phrasings in lockstep.

mod common;

use std::path::Path;

use common::*;

fn state(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint/state.json")).unwrap())
        .unwrap()
}

/// Python: the tensors of two safetensors files are equal in value (any float types).
const SAME_TENSORS: &str = r#"
import json, struct, sys
import numpy as np
def load(p):
    b = open(p, "rb").read()
    n = struct.unpack("<Q", b[:8])[0]
    h = json.loads(b[8:8 + n])
    t = {"F32": np.float32, "F16": np.float16}
    return {k: np.frombuffer(b[8 + n + v["data_offsets"][0]:8 + n + v["data_offsets"][1]], t[v["dtype"]]).astype(np.float32)
            for k, v in h.items() if k != "__metadata__"}
a, b = load(sys.argv[1]), load(sys.argv[2])
assert a.keys() == b.keys(), sorted(set(a) ^ set(b))
bad = [k for k in a if not np.array_equal(a[k], b[k])]
assert not bad, bad[:5]
"#;

#[test]
fn train_flow_checkpoints_resumes_bit_for_bit_and_branches_the_ablation() {
    let data = tmp("flowtrain-data");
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
    let a = tmp("flowtrain-a");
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
    let b = tmp("flowtrain-b");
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
    let c = tmp("flowtrain-c");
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
    // A second stage from a's weights with text dropout: it starts from them, and its
    // manifest names the null text and the guidance weight.
    let e = tmp("flowtrain-e");
    let e_s = e.display().to_string();
    let mut args = common.to_vec();
    args.extend([
        "--out",
        &e_s,
        "--steps",
        "2",
        "--init-from",
        &a_s,
        "--text-dropout",
        "0.5",
        "--guidance",
        "2.5",
    ]);
    let log = run_ok(&args);
    assert!(log.contains("text dropout 0.5"), "{log}");
    let same = std::process::Command::new("python3")
        .arg("-c")
        .arg(SAME_TENSORS)
        .arg(e.join("checkpoint/init.safetensors"))
        .arg(a.join("weights.safetensors"))
        .env("PYTHONPATH", repo().join(".deps/numpy/wheel"))
        .output()
        .unwrap();
    assert!(
        same.status.success(),
        "stage 2 starts from stage 1's weights: {}",
        String::from_utf8_lossy(&same.stderr)
    );
    let m = std::fs::read_to_string(e.join("manifest.toml")).unwrap();
    assert!(
        m.contains("guidance = 2.5") && m.contains("null_text = \"\""),
        "{m}"
    );
    // The guided model runs in the evaluation; guidance on a model without a null text is
    // refused with the reason.
    let lockstep = [
        "eval",
        "configs/g1_daji_lockstep.toml",
        "--behaviours",
        "walk_forward",
    ];
    let mut args = lockstep.to_vec();
    args.extend(["--seeds", "1", "--seconds", "1", "--flow-model", &e_s]);
    let v = eval_json(&args, "flowtrain-guided");
    assert!(
        v["controller"].as_str().unwrap().contains("guidance 2.5"),
        "{}",
        v["controller"]
    );
    let mut args = lockstep.to_vec();
    args.extend(["--flow-model", &a_s, "--guidance", "2"]);
    let out = daji().current_dir(repo()).args(&args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("trained with text dropout"),
        "{err}"
    );
    for p in [data, a, b, c, e] {
        let _ = std::fs::remove_dir_all(p);
    }
}

/// The committed models on held-out phrasings (never seen in training), in lockstep: the robot
/// stays up, walks forward when told to and raises its arms when told to. The thresholds are
/// below what REPORT.md measures (walk_forward 0.36 m/s, raise_arms hand correlation 0.76, 5
/// seeds each), because the model follows instructions only partly.
#[test]
fn committed_flow_and_act_follow_held_out_phrasings() {
    let v = eval_json(
        &[
            "eval",
            "configs/g1_daji_lockstep.toml",
            "--behaviours",
            "walk_forward,raise_arms",
            "--seeds",
            "1",
            "--seconds",
            "10",
        ],
        "flowtrain-eval",
    );
    assert!(
        v["controller"].as_str().unwrap().contains("held-out"),
        "{}",
        v["controller"]
    );
    let get = |name: &str| summary(&v, name).clone();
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
