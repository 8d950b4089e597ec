//! The engine comparison of `daji bench flow`: one DAJI-Flow velocity evaluation (the DiT) in
//! candle, which the node uses, against ONNX Runtime on the same weights and inputs. The ONNX
//! graph is written op by op from the safetensors by `nodes/reference/export_flow_onnx.py`
//! (PyPI `onnx`, fetched by set-up into `.deps/onnx`), independently of the Rust code.

use std::path::Path;
use std::time::Instant;

use candle_core::{Device, Tensor};
use daji_flow::model::FlowModel;
use ort::session::Session;
use ort::value::TensorRef;

pub struct EngineRows {
    pub candle_call: Vec<u64>,
    pub ort_call: Vec<u64>,
    pub candle_chunk: Vec<u64>,
    pub ort_chunk: Vec<u64>,
    pub max_diff: f32,
}

fn seeded(n: usize, seed: u64) -> Vec<f32> {
    let mut r = daji_msgs::Rng::new(seed);
    (0..n).map(|_| r.gaussian() as f32).collect()
}

/// `None` when the exporter's Python packages are not installed.
pub fn compare(manifest: &Path, reps: usize) -> anyhow::Result<Option<EngineRows>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let onnx_py = root.join(".deps/onnx/wheel");
    if !onnx_py.is_dir() {
        return Ok(None);
    }
    let out = std::env::temp_dir().join(format!("daji-flow-{}.onnx", std::process::id()));
    let st = std::process::Command::new("python3")
        .arg(root.join("nodes/reference/export_flow_onnx.py"))
        .arg(manifest)
        .arg(&out)
        .env(
            "PYTHONPATH",
            format!(
                "{}:{}",
                onnx_py.display(),
                root.join(".deps/numpy/wheel").display()
            ),
        )
        .status()?;
    anyhow::ensure!(st.success(), "export_flow_onnx.py failed");
    let model = FlowModel::load(manifest)?;
    let a = model.manifest.arch.clone();
    let net = &model.net;
    let dev = Device::Cpu;
    let (lt, lh) = (16usize, a.max_obs);
    let h_text = Tensor::from_vec(seeded(lt * a.d_text, 1), (lt, a.d_text), &dev)?;
    let hist = Tensor::from_vec(seeded(lh * a.d_z, 2), (lh, a.d_z), &dev)?;
    let x = seeded(a.chunk_len * a.d_z, 3);
    let xt = Tensor::from_vec(x.clone(), (a.chunk_len, a.d_z), &dev)?;
    let c = Tensor::cat(&[&h_text, &net.e_obs(&hist)?], 0)?;
    let c_vec: Vec<f32> = c.flatten_all()?.to_vec1()?;
    let lc = lt + lh;
    let s = 0.25f32;

    let env = daji_control::policy::onnx::runtime().map_err(|e| anyhow::anyhow!(e))?;
    let mut session = Session::builder(env)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .with_intra_threads(1)
        .map_err(|e| anyhow::anyhow!("{e}"))?
        .commit_from_file(&out)
        .map_err(|e| anyhow::anyhow!("ONNX Runtime cannot load {}: {e}", out.display()))?;
    let mut ort_velocity = |x: &[f32], s: f32| -> anyhow::Result<Vec<f32>> {
        let sv = [s];
        let e = |e: ort::Error| anyhow::anyhow!("ONNX Runtime: {e}");
        let o = session
            .run(ort::inputs![
                "x" => TensorRef::from_array_view(([a.chunk_len, a.d_z], x)).map_err(e)?,
                "s" => TensorRef::from_array_view(([1usize], &sv[..])).map_err(e)?,
                "c" => TensorRef::from_array_view(([lc, a.d_text], &c_vec[..])).map_err(e)?,
            ])
            .map_err(e)?;
        let (_, d) = o["v"].try_extract_tensor::<f32>().map_err(e)?;
        Ok(d.to_vec())
    };

    let prepared = net.prepare(&h_text, Some(&hist))?;
    let v_candle: Vec<f32> = net
        .velocity(&xt, s as f64, &prepared)?
        .flatten_all()?
        .to_vec1()?;
    let v_ort = ort_velocity(&x, s)?;
    let max_diff = v_candle
        .iter()
        .zip(&v_ort)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0f32, f32::max);

    let time = |f: &mut dyn FnMut() -> anyhow::Result<()>| -> anyhow::Result<Vec<u64>> {
        for _ in 0..3 {
            f()?;
        }
        let mut v = Vec::with_capacity(reps);
        for _ in 0..reps {
            let t0 = Instant::now();
            f()?;
            v.push(t0.elapsed().as_nanos() as u64);
        }
        Ok(v)
    };
    let steps = a.euler_steps;
    let candle_call = time(&mut || {
        net.velocity(&xt, s as f64, &prepared)?;
        Ok(())
    })?;
    // A chunk: C's keys/values once (candle prepares them; the ONNX graph recomputes them in
    // every call), then the Euler steps.
    let candle_chunk = time(&mut || {
        let p = net.prepare(&h_text, Some(&hist))?;
        let mut xs = xt.clone();
        for k in 0..steps {
            xs = (&xs + (net.velocity(&xs, k as f64 / steps as f64, &p)? / steps as f64)?)?;
        }
        Ok(())
    })?;
    let ort_call = time(&mut || {
        ort_velocity(&x, s)?;
        Ok(())
    })?;
    let ort_chunk = time(&mut || {
        let mut xs = x.clone();
        for k in 0..steps {
            let v = ort_velocity(&xs, k as f32 / steps as f32)?;
            for (a, b) in xs.iter_mut().zip(&v) {
                *a += b / steps as f32;
            }
        }
        Ok(())
    })?;
    let _ = std::fs::remove_file(&out);
    Ok(Some(EngineRows {
        candle_call,
        ort_call,
        candle_chunk,
        ort_chunk,
        max_diff,
    }))
}
