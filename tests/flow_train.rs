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
if sys.argv[3:] == ["pool"]:
    # a is b plus the pooled-text branch, whose output layer starts at zero.
    added = sorted(set(a) - set(b))
    assert added == ["dit.text_mlp.0.bias", "dit.text_mlp.0.weight", "dit.text_mlp.2.bias", "dit.text_mlp.2.weight"], added
    assert not np.any(a["dit.text_mlp.2.weight"]) and not np.any(a["dit.text_mlp.2.bias"])
    assert np.std(a["dit.text_mlp.0.weight"]) > 0.01
    a = {k: v for k, v in a.items() if k in b}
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
        // Validation is most of a 6-step run's time.
        "--val-items",
        "4",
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
    // manifest names the null text, the guidance weight and the text padding.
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
        "--text-pad-to",
        "128",
    ]);
    let log = run_ok(&args);
    assert!(log.contains("text dropout 0.5"), "{log}");
    // SAME_TENSORS on two weight files (with "pool": the first has the pooled-text branch).
    let same_tensors = |x: &std::path::Path, y: &std::path::Path, mode: &[&str]| {
        std::process::Command::new("python3")
            .arg("-c")
            .arg(SAME_TENSORS)
            .arg(x)
            .arg(y)
            .args(mode)
            .env("PYTHONPATH", repo().join(".deps/numpy/wheel"))
            .output()
            .unwrap()
    };
    let same = same_tensors(
        &e.join("checkpoint/init.safetensors"),
        &a.join("weights.safetensors"),
        &[],
    );
    assert!(
        same.status.success(),
        "a run with --init-from starts from the other model's weights: {}",
        String::from_utf8_lossy(&same.stderr)
    );
    let m = std::fs::read_to_string(e.join("manifest.toml")).unwrap();
    assert!(
        m.contains("guidance = 2.5") && m.contains("null_text = \"\""),
        "{m}"
    );
    // Trained on padded text features (as the shipped model's first stages), it says so.
    assert!(m.contains("pad_to = 128"), "{m}");
    // A stage with the pooled text from a model without it: the branch is added with its
    // output at zero (the run starts from a's function) and trained, here with foreign
    // histories and the text read-out's auxiliary loss.
    let f = tmp("flowtrain-f");
    let f_s = f.display().to_string();
    let pooled_stage = [
        "--init-from",
        &a_s,
        "--pooled-text",
        "--text-lr-mult",
        "10",
        "--p-foreign-history",
        "0.5",
        "--text-aux-weight",
        "0.5",
        "--extra-phrasings",
        "--no-self-conditioning",
        "--text-noise",
        "0.3",
        "--text-noise-off-span",
    ];
    let mut args = common.to_vec();
    args.extend(["--out", &f_s, "--steps", "2"]);
    args.extend(pooled_stage);
    let log = run_ok(&args);
    assert!(
        log.contains("pooled text on at 10× the learning rate")
            && log.contains("foreign histories 0.5")
            && log.contains("text read-out loss weight 0.5")
            && log.contains("text noise 0.3 off the text span)"),
        "{log}"
    );
    // With --extra-phrasings it trains on 15 phrasings per behaviour, and the read-out is
    // scored on all 28 held-out and 210 training phrasings.
    assert!(
        log.contains("14 behaviours, 210 training phrasings")
            && log.contains("text read-out: cross-entropy")
            && log.contains("/28 held-out and ")
            && log.contains("/210 training phrasings"),
        "{log}"
    );
    // Stopped after 1 step and resumed, the run (read-out and text noise included) is the
    // same bit for bit.
    let f2 = tmp("flowtrain-f2");
    let f2_s = f2.display().to_string();
    let mut args = common.to_vec();
    args.extend(["--out", &f2_s, "--steps", "2", "--stop-after", "1"]);
    args.extend(pooled_stage);
    run_ok(&args);
    run_ok(&["train", "flow", "--out", &f2_s, "--resume"]);
    for file in ["weights.safetensors", "text_head.safetensors"] {
        let x = std::fs::read(f.join("checkpoint").join(file)).unwrap();
        let y = std::fs::read(f2.join("checkpoint").join(file)).unwrap();
        assert!(x == y, "{file}: a resumed run differs from a straight one");
    }
    let same = same_tensors(
        &f.join("checkpoint/init.safetensors"),
        &a.join("weights.safetensors"),
        &["pool"],
    );
    assert!(
        same.status.success(),
        "the pooled stage starts from a's weights plus a zero-output branch: {}",
        String::from_utf8_lossy(&same.stderr)
    );
    let m = std::fs::read_to_string(f.join("manifest.toml")).unwrap();
    assert!(
        m.contains("text_pool = true") && m.contains("with 210 training phrasings"),
        "{m}"
    );
    assert!(m.contains("its branch at 10× the learning rate"), "{m}");
    assert!(
        m.contains("0.5 of the teacher-forced samples with the history of another behaviour")
            && m.contains("0.5 × the cross-entropy of a linear behaviour read-out")
            && m.contains(
                "Gaussian noise of 0.3 × its RMS on the pooled text feature off the span"
            ),
        "{m}"
    );
    // Refused, with the reason: without the pooled-text branch there is nothing to speed up
    // or add noise to, a noise that is not a number and a probability above 1.
    let g = tmp("flowtrain-g");
    let g_s = g.display().to_string();
    for (flag, value, reason) in [
        ("--text-lr-mult", "10", "needs the pooled-text branch"),
        ("--text-noise", "0.5", "needs the pooled-text branch"),
        ("--text-noise", "NaN", "text noise must be ≥ 0"),
        (
            "--p-foreign-history",
            "1.5",
            "--p-foreign-history must be in [0, 1]",
        ),
    ] {
        let mut args = common.to_vec();
        args.extend(["--out", &g_s, "--steps", "2", flag, value]);
        let out = daji().current_dir(repo()).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(reason), "{err}");
    }
    // With --more-phrasings (which implies --extra-phrasings), 23 phrasings per behaviour.
    let h = tmp("flowtrain-h");
    let h_s = h.display().to_string();
    let mut args = common.to_vec();
    args.extend(["--out", &h_s, "--steps", "1", "--more-phrasings"]);
    let log = run_ok(&args);
    assert!(
        log.contains("14 behaviours, 322 training phrasings"),
        "{log}"
    );
    // With --lexicon, the written phrasings and the corpus generated from the lexicon.
    let corpus = run_ok(&["train", "corpus"]);
    let mut args = common.to_vec();
    args.extend(["--out", &h_s, "--steps", "1", "--lexicon"]);
    let log = run_ok(&args);
    assert!(
        log.contains(&format!(
            "14 behaviours, {} training phrasings",
            corpus.lines().count()
        )) && corpus.lines().count() > 14 * 200,
        "{log}"
    );
    run_ok(&["flow", "info", &f_s]);
    // The open-loop probe of the committed model on this dataset: every behaviour from each
    // start, each chunk labelled with a dataset behaviour, and "stand still" from an empty
    // history plans standing. (This dataset's one switch sequence holds one behaviour, so
    // there is nothing to calibrate the labels on; on models/latents they are right on
    // 100 % of the switch-sequence chunks, REPORT.md.)
    let probe_json = data.join("probe.json");
    let probe = |more: &[&str]| {
        let json = probe_json.display().to_string();
        let mut args = vec![
            "train", "probe", "--data", &d, "--chunks", "2", "--json", &json,
        ];
        args.extend_from_slice(more);
        run_ok(&args)
    };
    let log = probe(&[]);
    assert!(
        log.contains("are right on — (none in this dataset)"),
        "{log}"
    );
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&probe_json).unwrap()).unwrap();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), 14 * 3, "14 behaviours × 3 starts");
    for r in rows {
        let labels = r["labels"].as_array().unwrap();
        assert_eq!(labels.len(), 2, "{r}");
        assert!(labels.iter().all(|l| l.as_str().is_some()), "{r}");
    }
    let stand = rows
        .iter()
        .find(|r| r["behaviour"] == "stand" && r["start"] == "empty")
        .unwrap();
    assert_eq!(stand["hit"], 1.0, "{stand}");
    // And how far apart the text encoder puts the phrasings: one row per behaviour, each
    // naming another behaviour as its nearest, with the share of its phrasings that a
    // nearest-mean read-out assigns to it; the summary line is their mean.
    let text_rows: Vec<&str> = log
        .lines()
        .skip_while(|l| !l.starts_with("text features"))
        .skip(2)
        .take_while(|l| !l.starts_with("nearest-mean read-out"))
        .collect();
    assert_eq!(text_rows.len(), 14, "{log}");
    let mut hits = 0.0;
    for l in &text_rows {
        let f: Vec<&str> = l.split_whitespace().collect();
        assert_eq!(f.len(), 5, "{l}");
        assert_ne!(f[0], f[3], "{l}");
        let within: f64 = f[1].parse().unwrap();
        let hit: f64 = f[2].trim_end_matches('%').parse().unwrap();
        let nearest: f64 = f[4].parse().unwrap();
        assert!(
            (-1.0..=1.0).contains(&within)
                && (-1.0..=1.0).contains(&nearest)
                && (0.0..=100.0).contains(&hit),
            "{l}"
        );
        hits += hit / 14.0;
    }
    let summary: f64 = log
        .lines()
        .find_map(|l| l.strip_prefix("nearest-mean read-out of the frozen text features: "))
        .and_then(|x| x.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{log}"));
    // Each row's share is rounded to a whole percent; every behaviour has 2 held-out phrasings.
    assert!((summary - hits).abs() < 0.5, "{summary} vs {hits}\n{log}");
    // A user's phrasing file: only its behaviours are probed, each from the three starts.
    let file = data.join("my_phrasings.toml");
    std::fs::write(
        &file,
        "stand = [\"wait right there\"]\nclap = [\"applause please\"]\n",
    )
    .unwrap();
    let log = probe(&["--phrasings", &file.display().to_string()]);
    let rows: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&probe_json).unwrap()).unwrap();
    let probed: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["text"].as_str().unwrap())
        .collect();
    assert_eq!(probed.len(), 2 * 3, "{log}");
    assert!(
        probed
            .iter()
            .all(|t| ["wait right there", "applause please"].contains(t)),
        "{probed:?}"
    );
    // The guided model runs in the evaluation (here on the second held-out set); guidance on
    // a model without a null text is refused with the reason.
    let lockstep = [
        "eval",
        "configs/g1_daji_lockstep.toml",
        "--behaviours",
        "walk_forward",
    ];
    let mut args = lockstep.to_vec();
    args.extend(["--seeds", "1", "--seconds", "1", "--flow-model", &e_s]);
    args.extend(["--phrasings", "test"]);
    let v = eval_json(&args, "flowtrain-guided");
    let controller = v["controller"].as_str().unwrap();
    assert!(
        controller.contains("guidance 2.5") && controller.contains("(test phrasings)"),
        "{controller}"
    );
    // Each rollout names the instructions it was given: here one test phrasing, at the start.
    let given = &v["rollouts"][0]["instructions"];
    let fresh =
        daji_offline::phrases::phrasings("walk_forward", daji_offline::phrases::Split::Test);
    assert!(
        given.as_array().is_some_and(|g| g.len() == 1
            && g[0][0].as_f64().is_some_and(|t| t < 0.05)
            && fresh.contains(&g[0][1].as_str().unwrap_or(""))),
        "{given}"
    );
    let mut args = lockstep.to_vec();
    args.extend(["--flow-model", &a_s, "--guidance", "2"]);
    let out = daji().current_dir(repo()).args(&args).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("trained with text dropout"),
        "{err}"
    );
    for p in [data, a, b, c, e, f, f2, g, h] {
        let _ = std::fs::remove_dir_all(p);
    }
}

/// The committed models on development phrasings (never seen in training), in lockstep: the
/// robot walks forward when told to, and raises its arms while standing when told to. The
/// thresholds sit below what REPORT.md measures, so that the test checks the models follow
/// these instructions, not the exact figures of one model: the walk is checked on its velocity
/// and on one rollout that stays up; a phrasing the understanding check refuses leaves the
/// robot standing.
#[test]
fn committed_flow_and_act_follow_held_out_phrasings() {
    let v = eval_json(
        &[
            "eval",
            "configs/g1_daji_lockstep.toml",
            "--behaviours",
            "walk_forward,raise_arms",
            "--seeds",
            "3",
            "--seconds",
            "10",
        ],
        "flowtrain-eval",
    );
    assert!(
        v["controller"].as_str().unwrap().contains("development"),
        "{}",
        v["controller"]
    );
    let get = |name: &str| summary(&v, name).clone();
    assert_eq!(
        get("raise_arms")["success_pct"],
        100.0,
        "{}",
        get("raise_arms")
    );
    let up = get("walk_forward")["success_pct"].as_f64().unwrap();
    assert!(
        up > 0.0,
        "no walk_forward rollout stays up: {}",
        get("walk_forward")
    );
    // The understanding check refuses a held-out phrasing far from every training one ("head
    // forward at a steady pace"); the robot then keeps standing. Every other walk_forward
    // rollout walks, and at least one is not refused.
    let mut walked = 0;
    for r in v["rollouts"].as_array().unwrap() {
        let vx = r["achieved"][0].as_f64().unwrap();
        let refused = r["refused"].as_array().is_some_and(|a| !a.is_empty());
        match r["scenario"].as_str().unwrap() {
            "walk_forward" if refused => {
                assert!(vx.abs() < 0.15, "refused, so it stands ({vx} m/s): {r}")
            }
            "walk_forward" => {
                assert!(vx > 0.15, "walks forward at {vx} m/s: {r}");
                walked += 1;
            }
            _ => {
                assert!(vx.abs() < 0.15, "stands while raising the arms ({vx} m/s)");
                let c = r["hand_correlation"].as_f64().unwrap();
                assert!(c > 0.5, "raises the arms (hand correlation {c})");
            }
        }
    }
    assert!(
        walked >= 1,
        "a walk_forward phrasing was understood and walked"
    );
}
