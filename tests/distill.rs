//! DAJI-Act distillation: the composite teacher, `daji train act` (checkpoint, resume,
//! reproducibility), `daji train extract`, and the committed distilled model, all on the real
//! MuJoCo G1 with the holosoma walker.

mod common;

use std::path::Path;

use common::*;

#[test]
fn composite_teacher_keeps_every_behaviour_up_under_pushes_and_tracks_it() {
    let v = eval_json(
        &[
            "eval",
            "configs/g1_act_lockstep.toml",
            "--behaviours",
            "all",
            "--teacher",
            "--seeds",
            "1",
            "--seconds",
            "10",
            "--push",
            "4:0.4",
        ],
        "teacher",
    );
    assert_eq!(v["all"]["success_pct"], 100.0, "{}", v["all"]);
    for s in v["summary"].as_array().unwrap() {
        let name = s["scenario"].as_str().unwrap();
        let arm = s["arm_error_rad"].as_f64().unwrap();
        let vel = s["velocity_error"].as_f64().unwrap();
        // Arms follow the script (gravity offset included), the walker its command.
        assert!(arm < 0.06, "{name}: arm error {arm}");
        assert!(vel < 0.35, "{name}: velocity error {vel}");
    }
    // Walking forward goes forward, turning turns.
    let fwd = summary(&v, "walk_forward")["achieved"][0].as_f64().unwrap();
    let yaw = summary(&v, "turn_left")["achieved"][2].as_f64().unwrap();
    assert!(fwd > 0.3 && yaw > 0.3, "vx {fwd}, yaw {yaw}");
}

fn log_rows(dir: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(dir.join("train_log.csv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

#[test]
fn distillation_trains_checkpoints_resumes_and_is_reproducible() {
    let (a, b) = (tmp("distill-runa"), tmp("distill-runb"));
    let small = [
        "--ticks-per-iter",
        "1200",
        "--steps-per-iter",
        "12",
        "--batch",
        "256",
    ];
    let args = |dir: &Path, it: &str| -> Vec<String> {
        let mut v: Vec<String> = ["train", "act", "--out"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        v.push(dir.display().to_string());
        v.extend(["--iterations".into(), it.into()]);
        v.extend(small.iter().map(|s| s.to_string()));
        v
    };
    let s = |v: &[String]| v.iter().map(String::as_str).collect::<Vec<_>>().join(" ");
    let run = |v: Vec<String>| run_ok(&v.iter().map(String::as_str).collect::<Vec<_>>());
    // Two iterations, then resumed for a third.
    let out = run(args(&a, "2"));
    assert!(out.contains("iter   2/2"), "{}: {out}", s(&args(&a, "2")));
    let mut resume = args(&a, "3");
    resume.push("--resume".into());
    let out = run(resume);
    assert!(
        out.contains("resuming") && out.contains("iter   3/3"),
        "{out}"
    );
    let rows = log_rows(&a);
    assert_eq!(rows.len(), 3, "one log line per iteration");
    // β: teacher-driven warm start, then half the ticks, then a quarter.
    let betas: Vec<f64> = rows.iter().map(|r| r[1].parse().unwrap()).collect();
    assert_eq!(betas, vec![1.0, 0.5, 0.25]);
    // The denoising loss falls from the zero-initialised network's while the data is still
    // mostly the teacher's (later iterations of so short a run see the falls of a student
    // trained for seconds).
    let mse: Vec<f64> = rows.iter().map(|r| r[6].parse().unwrap()).collect();
    assert!(
        mse.iter().all(|m| m.is_finite()) && mse[1] < 0.9 * mse[0],
        "mse per iteration {mse:?}"
    );
    // The result is a trained model the deployment loader reads.
    let m = std::fs::read_to_string(a.join("manifest.toml")).unwrap();
    assert!(
        m.contains("trained = true") && m.contains("daji train act"),
        "{m}"
    );
    let info = run_ok(&["act", "info", &a.display().to_string()]);
    assert!(info.contains("mean/std from the weights file"), "{info}");

    // Same seed, same command: the same weights, bit for bit.
    run(args(&b, "2"));
    let mut b3 = args(&b, "3");
    b3.push("--resume".into());
    run(b3);
    let wa = std::fs::read(a.join("weights.safetensors")).unwrap();
    let wb = std::fs::read(b.join("weights.safetensors")).unwrap();
    assert!(wa == wb, "two runs with seed 1 differ");
    for d in [a, b] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The tensors of a safetensors file, as raw bytes by name.
fn tensors(file: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(file).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(n, t)| (n, t.data().to_vec()))
        .collect()
}

#[test]
fn a_fine_tune_with_a_frozen_encoder_keeps_e_ref_and_the_normalisation_bit_for_bit() {
    let out = tmp("distill-finetune");
    let o = out.display().to_string();
    let log = run_ok(&[
        "train",
        "act",
        "--out",
        &o,
        "--init-from",
        "models/daji-act-g1",
        "--freeze-encoder",
        "--warm-iterations",
        "0",
        "--prefill-ticks",
        "600",
        "--warmup-steps",
        "4",
        "--iterations",
        "1",
        "--ticks-per-iter",
        "600",
        "--steps-per-iter",
        "8",
        "--batch",
        "256",
        "--lr",
        "1e-4",
        "--seed",
        "3",
    ]);
    assert!(
        log.contains("E_ref frozen") && log.contains("iter   1/1"),
        "{log}"
    );
    // The buffer starts with the initial student's rollouts: after one iteration it holds
    // both collections.
    // (whole episodes: at least the 600 ticks asked for).
    let prefill: usize = log
        .split("prefill: ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no prefill line: {log}"));
    assert!(prefill >= 600, "{log}");
    let rows = log_rows(&out);
    assert_eq!(rows.len(), 1);
    // Student-driven from the first tick.
    assert_eq!(rows[0][1], "0", "β of the fine-tune's first iteration");
    let ticks: usize = rows[0][4].parse().unwrap();
    assert_eq!(
        rows[0][5].parse::<usize>().unwrap(),
        prefill + ticks,
        "buffer rows"
    );
    let (before, after) = (
        tensors(Path::new("models/daji-act-g1/weights.safetensors")),
        tensors(&out.join("weights.safetensors")),
    );
    assert_eq!(
        before.keys().collect::<Vec<_>>(),
        after.keys().collect::<Vec<_>>()
    );
    let mut changed = 0;
    for (name, b) in &before {
        if name.starts_with("e_ref.") || name.starts_with("obs_norm.") {
            assert!(after[name] == *b, "{name} changed");
        } else if after[name] != *b {
            changed += 1;
        }
    }
    assert!(changed > 10, "only {changed} trained tensors moved");
    let m = std::fs::read_to_string(out.join("manifest.toml")).unwrap();
    assert!(
        m.contains("trained = true")
            && m.contains("a fine-tune started from models/daji-act-g1")
            && m.contains("E_ref frozen"),
        "{m}"
    );
    let _ = std::fs::remove_dir_all(&out);

    // A model that cannot be a starting point is named, and so is the missing --init-from.
    for (args, needle) in [
        (
            vec!["--init-from", "models/nope"],
            "--init-from models/nope",
        ),
        (vec!["--freeze-encoder"], "--init-from"),
    ] {
        let bad = daji()
            .args(["train", "act", "--out", &o])
            .args(&args)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(
            !bad.status.success() && err.contains(needle),
            "{args:?}: {err}"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn the_distilled_model_walks_turns_and_waves_from_reference_latents() {
    let v = eval_json(
        &[
            "eval",
            "configs/g1_act_lockstep.toml",
            "--behaviours",
            "walk_forward,turn_left,wave_left,walk_and_wave",
            "--seeds",
            "1",
            "--seconds",
            "10",
        ],
        "student",
    );
    assert_eq!(v["all"]["success_pct"], 100.0, "{}", v["all"]);
    let fwd = summary(&v, "walk_forward")["achieved"][0].as_f64().unwrap();
    let yaw = summary(&v, "turn_left")["achieved"][2].as_f64().unwrap();
    assert!(fwd > 0.25 && yaw > 0.25, "vx {fwd}, yaw {yaw}");
    for g in ["wave_left", "walk_and_wave"] {
        let arm = summary(&v, g)["arm_error_rad"].as_f64().unwrap();
        assert!(arm < 0.15, "{g}: arm error {arm}");
    }
}

#[test]
fn extracted_latents_are_labelled_finite_and_tell_behaviours_apart() {
    let out = tmp("distill-latents");
    run_ok(&[
        "train",
        "extract",
        "--model",
        "models/daji-act-g1",
        "--out",
        &out.display().to_string(),
        "--seconds",
        "4",
        "--switch-sequences",
        "2",
    ]);
    let index: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("index.json")).unwrap()).unwrap();
    let behaviours = index["behaviours"].as_array().unwrap();
    let seqs = index["sequences"].as_array().unwrap();
    assert_eq!(seqs.len(), behaviours.len() + 2);
    let bytes = std::fs::read(out.join("latents.safetensors")).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let lat = st.tensor("latents").unwrap();
    let lab = st.tensor("labels").unwrap();
    let rows = seqs.len() * 200;
    assert_eq!(lat.shape(), &[rows, 64]);
    assert_eq!(lab.shape(), &[rows]);
    let f = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect()
    };
    let (z, l) = (f(lat.data()), f(lab.data()));
    assert!(z.iter().all(|v| v.is_finite()));
    // The constant sequences carry their own label on every row.
    for (i, s) in seqs.iter().take(behaviours.len()).enumerate() {
        let r0 = s["first_row"].as_u64().unwrap() as usize;
        assert!(
            l[r0..r0 + 200].iter().all(|&x| x == i as f32),
            "sequence {i}"
        );
    }
    // Mean latents: standing and walking forward are far apart, compared with the spread
    // of standing's latents over time.
    let mean = |i: usize| -> Vec<f32> {
        let r0 = i * 200;
        (0..64)
            .map(|d| (r0..r0 + 200).map(|r| z[r * 64 + d]).sum::<f32>() / 200.0)
            .collect()
    };
    let name = |n: &str| behaviours.iter().position(|b| b == n).unwrap();
    let (stand, walk) = (mean(name("stand")), mean(name("walk_forward")));
    let gap: f32 = stand
        .iter()
        .zip(&walk)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f32>()
        .sqrt();
    assert!(gap > 0.5, "stand vs walk_forward mean latents {gap}");
    let _ = std::fs::remove_dir_all(out);
}

/// The shipped model walking on E_ref's walk latents; then the chunks stop (a dead generator):
/// after the grace period Act decodes the model's learned stop latent and the robot comes to a
/// stand, up and nearly still, instead of jumping to the default pose.
#[test]
fn the_shipped_model_stops_to_a_stand_when_its_intents_stop_while_walking() {
    use daji_control::act::{ActController, ActParams};
    use daji_control::intent::IntentSource;
    use daji_msgs::{IntentChunk, Message, CHUNK_LEN};
    use daji_offline::teacher;
    let model = repo().join("models/daji-act-g1");
    let mut act = ActController::load(ActParams::new(model.clone()), &repo()).unwrap();
    assert!(
        act.model.manifest.stop_latent.is_some(),
        "the shipped model has a stop latent"
    );
    let spec = daji_control::policy::PolicySpec::load(
        &repo().join("configs/policies/holosoma_g1_walk.toml"),
    )
    .unwrap();
    let walk = teacher::reference_from_spec(
        &spec,
        teacher::Script::constant(teacher::behaviour("walk_forward").unwrap()),
        400,
    );
    let latents = teacher::encode_reference(&mut act.model, &walk).unwrap();
    let cfg = daji_sim::SimConfig {
        model: g1_model(),
        mode: daji_sim::SimMode::Lockstep,
        ..Default::default()
    };
    let mut sim = daji_sim::G1Sim::new(&cfg, &repo()).unwrap();
    let dt = act.dt_ns();
    let walk_ticks = 13 * CHUNK_LEN; // 3.9 s of walking, then nothing
    let chunk = |k: usize| {
        let mut c = IntentChunk::zeroed();
        c.chunk_index = k as u64;
        c.first_frame_ns = (k * CHUNK_LEN) as u64 * dt;
        c.latents
            .copy_from_slice(&latents[k * CHUNK_LEN..(k + 1) * CHUNK_LEN]);
        c
    };
    act.push_chunk(&chunk(0)).unwrap();
    let mut walked_x = 0.0;
    let mut sources = std::collections::BTreeMap::new();
    for tick in 0..walk_ticks + 300 {
        // One chunk ahead of the robot, as DAJI-Flow keeps them, until the generator dies.
        let next = tick / CHUNK_LEN + 1;
        if tick % CHUNK_LEN == 0 && (next + 1) * CHUNK_LEN <= walk_ticks {
            act.push_chunk(&chunk(next)).unwrap();
        }
        let s = sim.state();
        if tick == walk_ticks {
            walked_x = s.privileged.base_pos[0];
        }
        let t = act.tick(&s);
        *sources
            .entry((tick >= walk_ticks, t.source as u32))
            .or_insert(0) += 1;
        assert!(t.command.is_valid(), "tick {tick}");
        sim.tick(Some(&t.command), (sim.sim_time() * 1e9).round() as u64);
        assert!(
            sim.pelvis_height() > 0.5,
            "tick {tick}: the robot fell ({:.3} m)",
            sim.pelvis_height()
        );
    }
    let s = sim.state();
    let speed = s.privileged.base_lin_vel[0].hypot(s.privileged.base_lin_vel[1]);
    assert!(walked_x > 0.5, "it walked first ({walked_x:.2} m)");
    assert!(
        speed < 0.15,
        "standing 6 s after the intents stopped, not walking ({speed:.2} m/s)"
    );
    assert_eq!(
        sources.get(&(false, IntentSource::Chunk as u32)),
        Some(&walk_ticks),
        "it walked on chunks: {sources:?}"
    );
    assert!(
        sources
            .get(&(true, IntentSource::Stop as u32))
            .copied()
            .unwrap_or(0)
            > 250,
        "the learned stop ran: {sources:?}"
    );
}
