//! `daji bench flow`: DAJI-Flow chunk latency for the `small` and `paper` presets, text
//! encoding per instruction, and instruction-switch latency (new text → first chunk using it).

use std::path::Path;
use std::time::Instant;

use candle_core::{DType, Device};
use daji_control::intent::ChunkDue;
use daji_flow::model::{FlowManifest, FlowModel, TextSpec, MANIFEST_FORMAT};
use daji_flow::net::{FlowArch, FlowNet};
use daji_flow::FlowGenerator;
use daji_msgs::{ExecutedIntent, Message, CHUNK_LEN};
use daji_runtime::telemetry::percentile;

const PHRASES: [&str; 8] = [
    "walk forward",
    "turn left slowly",
    "stand still",
    "wave your right hand",
    "walk in a circle",
    "a person walks backwards carefully",
    "raise both arms above your head",
    "go straight ahead and then stop",
];

fn pct(mut v: Vec<u64>) -> (f64, f64, f64) {
    v.sort_unstable();
    (
        percentile(&v, 0.5) as f64 / 1e6,
        percentile(&v, 0.99) as f64 / 1e6,
        *v.last().unwrap_or(&0) as f64 / 1e6,
    )
}

/// Feeds a full 120-frame executed history, then times `n` chunks.
fn chunks(gen: &mut FlowGenerator, n: usize) -> anyhow::Result<Vec<u64>> {
    let dt = gen.dt_ns();
    for k in 0..120u64 {
        let mut e = ExecutedIntent::zeroed();
        e.robot_time_ns = k * dt;
        e.latent[0] = (k as f32 * 0.1).sin();
        gen.observe(&e);
    }
    let mut v = Vec::new();
    for i in 0..n as u64 {
        let due = ChunkDue {
            chunk_index: i,
            first_frame_ns: (120 + i * CHUNK_LEN as u64) * dt,
        };
        let t0 = Instant::now();
        gen.generate(due)?;
        v.push(t0.elapsed().as_nanos() as u64);
    }
    Ok(v)
}

pub fn run(small_chunks: usize, paper_chunks: usize) -> anyhow::Result<()> {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "?".into());
    let tmp = std::env::temp_dir().join(format!("daji-bench-flow-{}", std::process::id()));
    let file = crate::flow_cmd::init(&tmp, "small", 1, "minilm", true)?;
    let mut gen = FlowGenerator::new(
        FlowModel::load(&file)?,
        daji_flow::text::load(
            &FlowModel::load(&file)?.manifest.text,
            file.parent().unwrap(),
        )?,
        "stand still",
        0,
        50.0,
    )?;
    // Text encoding, per instruction.
    let mut enc = Vec::new();
    for r in 0..5 {
        for (i, p) in PHRASES.iter().enumerate() {
            let t0 = Instant::now();
            gen.set_instruction((r * 10 + i) as u64, p)?;
            enc.push(t0.elapsed().as_nanos() as u64);
        }
    }
    let small = chunks(&mut gen, small_chunks)?;
    // Classifier-free guidance, both branches in one pass per Euler step (the seeded model gets a
    // null text for this; the time does not depend on the weights).
    gen.model.manifest.null_text = Some(String::new());
    gen.set_guidance(2.0)?;
    gen.clear_history();
    let guided = chunks(&mut gen, small_chunks)?;
    gen.set_guidance(1.0)?;
    let passes = guidance_passes(&gen.model.net, small_chunks)?;
    // Switch: a new instruction arrives → encoded → the next chunk generated with it.
    let mut switch = Vec::new();
    for (i, p) in PHRASES.iter().cycle().take(24).enumerate() {
        let t0 = Instant::now();
        gen.set_instruction(1000 + i as u64, p)?;
        gen.generate(ChunkDue {
            chunk_index: 9999,
            first_frame_ns: (5000 + i as u64 * 15) * gen.dt_ns(),
        })?;
        switch.push(t0.elapsed().as_nanos() as u64);
    }
    // Engine: candle against ONNX Runtime on the same small-preset weights.
    let engines = super::flow_ort::compare(&file, 40)?;
    let _ = std::fs::remove_dir_all(&tmp);

    // The paper preset: DiT-B over 2560-d text tokens. Its encoder (Qwen3-VL-4B) is not
    // installed: hashed-word features of the same width stand in; zero weights (the time of a
    // dense forward does not depend on the values).
    let arch = FlowArch::paper();
    let net = FlowNet::new(
        arch.clone(),
        candle_nn::VarBuilder::zeros(DType::F32, &Device::Cpu),
    )?;
    let model = FlowModel {
        file: "(in memory, zero weights)".into(),
        manifest: FlowManifest {
            format: MANIFEST_FORMAT.into(),
            name: "paper preset (zero weights, timing only)".into(),
            trained: false,
            weights: String::new(),
            provenance: String::new(),
            text: TextSpec::HashedWords {
                d_text: arch.d_text,
            },
            arch: arch.clone(),
            guidance: 1.0,
            null_text: None,
        },
        net,
    };
    let text = daji_flow::text::load(&model.manifest.text, Path::new("."))?;
    let mut paper_gen = FlowGenerator::new(model, text, "stand still", 0, 50.0)?;
    paper_gen.set_instruction(1, "walk forward and then turn left")?;
    let paper = chunks(&mut paper_gen, paper_chunks)?;

    let s = FlowArch::small();
    println!(
        "DAJI-Flow on {} ({} cores), candle 0.11, {threads} thread(s); history 120 frames, {} Euler steps",
        super::common::cpu_model(),
        std::thread::available_parallelism().map_or(1, |n| n.get()),
        s.euler_steps
    );
    println!(
        "small: DiT {}×{} ({} heads), MiniLM text (384); paper: DiT {}×{} ({} heads), 2560-d text",
        s.blocks, s.width, s.heads, arch.blocks, arch.width, arch.heads
    );
    println!("{:<58} {:>9} {:>9} {:>9}", "", "p50 ms", "p99 ms", "max ms");
    let row = |label: &str, v: Vec<u64>| {
        let (a, b, c) = pct(v);
        println!("{label:<58} {a:>9.1} {b:>9.1} {c:>9.1}");
        a
    };
    let p_small = row(
        &format!("chunk, small preset ({small_chunks} chunks)"),
        small,
    );
    let p_guided = row(
        "chunk, small preset, guided (w = 2: both branches in one pass)",
        guided,
    );
    row("text encoding per instruction (all-MiniLM-L6-v2)", enc);
    row(
        "instruction switch: encode + first chunk with it (small)",
        switch,
    );
    row(
        &format!("chunk, paper preset ({paper_chunks} chunks)"),
        paper,
    );
    println!(
        "budget: a chunk lasts 300 ms; goal small preset p50 guided (as deployed) ≤ 40 ms: {}, plain ≤ 25 ms: {} (guided / plain {:.2}×)",
        if p_guided <= 40.0 { "met" } else { "NOT met" },
        if p_small <= 25.0 { "met" } else { "NOT met" },
        p_guided / p_small
    );
    let one = row(
        "DiT of a guided chunk (4 Euler steps, w = 2), one pass",
        passes.0,
    );
    let two = row(
        "  the same in two passes per step (baseline: cond, then null)",
        passes.1,
    );
    println!(
        "  one pass / two passes: {:.2}× the time; max |Δ chunk| = {:.2e}",
        one / two,
        passes.2
    );
    match engines {
        None => println!(
            "engine comparison skipped: ONNX export needs PyPI onnx in .deps/onnx (scripts/setup.sh)"
        ),
        Some(e) => {
            println!(
                "engine, small preset, same weights and inputs (ONNX graph exported by nodes/reference/export_flow_onnx.py), 1 thread:"
            );
            let c = row("  DiT velocity call, candle (cross-attn K/V prepared)", e.candle_call);
            let o = row("  DiT velocity call, ONNX Runtime (K/V in the graph)", e.ort_call);
            let cc = row("  DiT part of a chunk (K/V + 4 Euler steps), candle", e.candle_chunk);
            let oc = row("  DiT part of a chunk (4 Euler steps), ONNX Runtime", e.ort_chunk);
            println!(
                "  parity: max |v_candle − v_ort| = {:.2e}; ONNX Runtime / candle: call {:.2}×, chunk {:.2}× the time",
                e.max_diff,
                o / c,
                oc / cc
            );
        }
    }
    Ok(())
}

/// A guided chunk's DiT part on `net` (conditioning prepared once, 4 Euler steps), timed `n`
/// times with both branches in one pass ([`FlowNet::sample_guided`]) and in two passes per
/// step; returns both series and the largest difference of the chunks.
fn guidance_passes(net: &FlowNet, n: usize) -> anyhow::Result<(Vec<u64>, Vec<u64>, f32)> {
    use candle_core::Tensor;
    let a = &net.arch;
    let dev = Device::Cpu;
    let text = Tensor::randn(0f32, 1.0, (8, a.d_text), &dev)?;
    let null = Tensor::randn(0f32, 1.0, (1, a.d_text), &dev)?;
    let hist = Tensor::randn(0f32, 1.0, (a.max_obs, a.d_z), &dev)?;
    let noise = Tensor::randn(0f32, 1.0, (a.chunk_len, a.d_z), &dev)?;
    let c = net.prepare(&text, Some(&hist))?;
    let u = net.prepare(&null, Some(&hist))?;
    let m = a.euler_steps;
    let two_pass = || -> anyhow::Result<Tensor> {
        let mut x = noise.clone();
        for k in 0..m {
            let s = k as f64 / m as f64;
            let vc = net.velocity(&x, s, &c)?;
            let vu = net.velocity(&x, s, &u)?;
            let v = ((vc * 2.0)? - vu)?;
            x = (x + (v / m as f64)?)?;
        }
        Ok(x)
    };
    let diff = (net.sample_guided(&noise, &c, Some((&u, 2.0)))? - two_pass()?)?
        .abs()?
        .max_all()?
        .to_scalar::<f32>()?;
    let (mut one, mut two) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let t0 = Instant::now();
        net.sample_guided(&noise, &c, Some((&u, 2.0)))?;
        one.push(t0.elapsed().as_nanos() as u64);
        let t0 = Instant::now();
        two_pass()?;
        two.push(t0.elapsed().as_nanos() as u64);
    }
    Ok((one, two, diff))
}
