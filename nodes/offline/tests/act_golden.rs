//! Golden-vector parity of DAJI-Act against the independent numpy reference
//! (`nodes/reference/daji_act_ref.py`): E_prop, E_ref, one denoiser call and the full 2-step
//! DDIM decode, on seeded paper-size weights written to a real model file.

use std::path::{Path, PathBuf};

use daji_control::act::manifest::{ActManifest, RobotSpec, MANIFEST_FORMAT};
use daji_control::act::{ActArch, ActModel, ActNet};
use daji_control::nn::TensorWriter;
use daji_control::obs::ActObsScales;
use daji_msgs::Rng;
use daji_msgs::JOINT_NAMES;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn manifest(arch: ActArch) -> ActManifest {
    ActManifest {
        format: MANIFEST_FORMAT.into(),
        name: "golden-test (UNTRAINED)".into(),
        trained: false,
        weights: "weights.safetensors".into(),
        provenance: "seeded for the golden-vector test".into(),
        arch,
        robot: RobotSpec {
            joint_names: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            default_q: (0..29).map(|i| 0.01 * i as f32).collect(),
            action_scale: vec![0.25; 29],
            action_clip: 100.0,
            kp: vec![40.0; 29],
            kd: vec![2.0; 29],
            control_hz: 50.0,
        },
        obs: ActObsScales::default(),
        stop_latent: None,
    }
}

fn gaussian(rng: &mut Rng, n: usize, s: f64) -> Vec<f32> {
    (0..n).map(|_| (rng.gaussian() * s) as f32).collect()
}

fn max_err(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// The parity check below, once per kernel set this CPU runs (each picked by
/// `$DAJI_KERNELS` in a child process, since a process picks its kernels once).
#[test]
fn every_kernel_this_cpu_runs_matches_the_numpy_reference_in_f32_and_f16() {
    let kernels = daji_control::nn::supported_kernels();
    assert!(
        kernels.len() >= 2,
        "a vector kernel set and the portable one: {kernels:?}"
    );
    for k in kernels {
        let out = std::process::Command::new(std::env::current_exe().unwrap())
            .args([
                "--ignored",
                "--exact",
                "--nocapture",
                "parity_with_the_kernels_of_daji_kernels",
            ])
            .env("DAJI_KERNELS", k)
            .output()
            .unwrap();
        let log = format!(
            "{}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        eprintln!("--- kernels {k} ---\n{log}");
        assert!(out.status.success(), "kernels {k}: {log}");
        assert!(
            log.contains("1 passed"),
            "kernels {k} ran its parity test: {log}"
        );
    }
}

/// Rounds every weight matrix of a model file to half precision (biases and vectors stay
/// f32, as in the f16 deployment path), so numpy on the rounded file is the exact reference
/// of the f16 kernels.
fn round_weights_to_f16(model_dir: &Path, to: &Path) -> PathBuf {
    use daji_control::nn::{f16_to_f32, f32_to_f16, read_shapes, Tensors};
    std::fs::create_dir_all(to).unwrap();
    let weights = model_dir.join("weights.safetensors");
    let shapes = read_shapes(&weights).unwrap();
    let mut t = Tensors::load(&weights).unwrap();
    let mut w = TensorWriter::default();
    let mut names: Vec<_> = shapes.keys().cloned().collect();
    names.sort();
    for name in names {
        let shape = &shapes[&name].1;
        let mut v = t.take(&name, shape).unwrap();
        if shape.len() == 2 {
            v.iter_mut().for_each(|x| *x = f16_to_f32(f32_to_f16(*x)));
        }
        w.add(&name, shape, &v);
    }
    w.write(&to.join("weights.safetensors")).unwrap();
    std::fs::copy(model_dir.join("manifest.toml"), to.join("manifest.toml")).unwrap();
    to.join("manifest.toml")
}

#[test]
#[ignore = "run once per kernel set by every_kernel_this_cpu_runs_matches_the_numpy_reference_in_f32_and_f16"]
fn parity_with_the_kernels_of_daji_kernels() {
    let want_kernels = std::env::var("DAJI_KERNELS").unwrap_or_default();
    if !want_kernels.is_empty() {
        assert_eq!(daji_control::nn::kernel_name(), want_kernels);
    }
    eprintln!("kernels: {}", daji_control::nn::kernel_name());
    let dir = std::env::temp_dir().join(format!("daji-act-golden-{}", std::process::id()));
    let arch = ActArch::default();
    // Random final layers: with the paper's zero init the decode would be trivially zero.
    let mut net = ActNet::seeded(arch.clone(), 42, false);
    let mut nrng = Rng::new(11);
    let mean = gaussian(&mut nrng, arch.d_prop, 0.3);
    let std: Vec<f32> = (0..arch.d_prop)
        .map(|_| 0.5 + nrng.uniform() as f32)
        .collect();
    net.set_obs_norm(mean, std).unwrap();
    let file = ActModel::save(&manifest(arch.clone()), &net, &dir).unwrap();
    let mut model = ActModel::load(&file).unwrap();
    let net = &mut model.net;

    let mut rng = Rng::new(7);
    let obs = gaussian(&mut rng, arch.d_prop, 1.0);
    let o_ref = gaussian(&mut rng, arch.d_ref, 1.0);
    let z = gaussian(&mut rng, arch.d_z, 1.0);
    let noise = gaussian(&mut rng, arch.d_act, 1.0);
    let x_tau = gaussian(&mut rng, arch.d_act, 1.0);
    let tau = 17.0f32;
    let inputs = dir.join("inputs.safetensors");
    let mut w = TensorWriter::default();
    w.add("obs", &[arch.d_prop], &obs);
    w.add("o_ref", &[arch.d_ref], &o_ref);
    w.add("z", &[arch.d_z], &z);
    w.add("noise", &[arch.d_act], &noise);
    w.add("x_tau", &[arch.d_act], &x_tau);
    w.add("tau", &[1], &[tau]);
    w.write(&inputs).unwrap();

    let mut g = daji_reference::golden(&root(), "daji_act_ref.py", &file, &inputs).unwrap();

    let mut feat = vec![0.0; arch.d_feat()];
    net.e_prop(&obs, &mut feat);
    let e = max_err(&feat, &g.take("e_prop", &[arch.d_feat()]).unwrap());
    assert!(e <= 1e-4, "E_prop: max error {e}");
    eprintln!("E_prop: max |Rust − numpy| = {e:.2e}");
    assert!(feat.iter().any(|v| v.abs() > 0.1), "non-trivial feature");

    let (mut mu, mut logvar) = (vec![0.0; arch.d_z], vec![0.0; arch.d_z]);
    net.e_ref(&o_ref, &mut mu, &mut logvar);
    let e = max_err(&mu, &g.take("e_ref_mu", &[arch.d_z]).unwrap());
    assert!(e <= 1e-4, "E_ref μ: max error {e}");
    let e = max_err(&logvar, &g.take("e_ref_logvar", &[arch.d_z]).unwrap());
    assert!(e <= 1e-4, "E_ref log σ²: max error {e}");

    let mut cond = feat.clone();
    cond.extend_from_slice(&z);
    let mut x0 = vec![0.0; arch.d_act];
    net.denoise(&x_tau, tau as f64, &cond, &mut x0);
    let e = max_err(&x0, &g.take("denoise", &[arch.d_act]).unwrap());
    assert!(e <= 1e-4, "one denoiser call: max error {e}");
    eprintln!("one denoiser call: max |Rust − numpy| = {e:.2e}");
    assert!(x0.iter().any(|v| v.abs() > 0.1), "non-trivial x̂₀: {x0:?}");

    let mut action = vec![0.0; arch.d_act];
    net.decode(&feat, &z, &noise, &mut action);
    let want = g.take("decode", &[arch.d_act]).unwrap();
    let e = max_err(&action, &want);
    assert!(e <= 1e-4, "2-step DDIM decode: max error {e}");
    eprintln!("2-step DDIM decode: max |Rust − numpy| = {e:.2e}");

    let ab = g.take("alpha_bar", &[arch.diffusion_steps + 1]).unwrap();
    for (t, v) in ab.iter().enumerate() {
        assert!(
            (net.schedule().alpha_bar(t) as f32 - v).abs() < 1e-6,
            "ᾱ_{t}"
        );
    }

    // The candle implementation (training, framework engine) agrees too.
    let dev = candle_core::Device::Cpu;
    let cn = daji_offline::act_candle::ActNetCandle::load(
        arch.clone(),
        &dir.join("weights.safetensors"),
        &dev,
    )
    .unwrap();
    let t = |v: &[f32]| candle_core::Tensor::from_slice(v, (1, v.len()), &dev).unwrap();
    let row = |x: candle_core::Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let cf = cn.e_prop(&t(&obs)).unwrap();
    assert!(max_err(&row(cf.clone()), &feat) <= 1e-4, "candle E_prop");
    let tau_t = candle_core::Tensor::from_slice(&[tau], 1, &dev).unwrap();
    let e = max_err(
        &row(cn.denoise(&t(&x_tau), &tau_t, &t(&cond)).unwrap()),
        &x0,
    );
    assert!(e <= 1e-4, "candle denoiser: {e}");
    let e = max_err(&row(cn.decode(&cf, &t(&z), &t(&noise)).unwrap()), &want);
    assert!(e <= 1e-4, "candle decode: {e}");
    let (cmu, clv) = cn.e_ref(&t(&o_ref)).unwrap();
    assert!(max_err(&row(cmu), &mu) <= 1e-4 && max_err(&row(clv), &logvar) <= 1e-4);

    // The half-precision deployment path stays close to f32 (not bit-exact by design)…
    if net.use_f16(true) {
        let mut a16 = vec![0.0; arch.d_act];
        net.e_prop(&obs, &mut feat);
        net.decode(&feat, &z, &noise, &mut a16);
        let e = max_err(&a16, &want);
        assert!(e <= 1e-2, "f16 weights: max error {e} in raw action units");
        // …and is exact against numpy on the same weights rounded to f16.
        let rounded = round_weights_to_f16(&dir, &dir.join("f16"));
        let mut g16 =
            daji_reference::golden(&root(), "daji_act_ref.py", &rounded, &inputs).unwrap();
        let mut m16 = ActModel::load(&rounded).unwrap();
        assert!(m16.net.use_f16(true));
        let mut feat16 = vec![0.0; arch.d_feat()];
        m16.net.e_prop(&obs, &mut feat16);
        let e = max_err(&feat16, &g16.take("e_prop", &[arch.d_feat()]).unwrap());
        assert!(e <= 1e-4, "f16 kernels, E_prop: max error {e}");
        m16.net.decode(&feat16, &z, &noise, &mut a16);
        let e = max_err(&a16, &g16.take("decode", &[arch.d_act]).unwrap());
        assert!(e <= 1e-4, "f16 kernels, 2-step DDIM decode: max error {e}");
        eprintln!("f16 kernels, 2-step DDIM decode: max |Rust − numpy on f16 weights| = {e:.2e}");
    } else {
        eprintln!("no half-precision kernel in this set");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn model_files_with_wrong_shapes_or_manifests_are_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("daji-act-bad-{}", std::process::id()));
    let arch = ActArch::default();
    let net = ActNet::seeded(arch.clone(), 1, true);
    let file = ActModel::save(&manifest(arch.clone()), &net, &dir).unwrap();
    assert!(ActModel::load(&dir).is_ok(), "a folder works too");

    // Manifest says width 128: every denoiser tensor is the wrong shape; the first is named.
    let text = std::fs::read_to_string(&file).unwrap();
    std::fs::write(&file, text.replace("width = 256", "width = 128")).unwrap();
    let e = ActModel::load(&file).unwrap_err().to_string();
    assert!(
        e.contains("weights.safetensors")
            && e.contains("den.x_in.weight")
            && e.contains("[128, 29]"),
        "{e}"
    );
    // Joint order from another robot.
    std::fs::write(
        &file,
        text.replace("\"left_hip_pitch_joint\"", "\"hip_pitch\""),
    )
    .unwrap();
    let e = ActModel::load(&file).unwrap_err().to_string();
    assert!(
        e.contains("joint_names[0]") && e.contains("hip_pitch"),
        "{e}"
    );
    // An unknown key, with its line.
    std::fs::write(&file, format!("{text}\nsurprise = 1\n")).unwrap();
    let e = ActModel::load(&file).unwrap_err().to_string();
    assert!(e.contains("surprise") && e.contains("line"), "{e}");
    // Missing weights file.
    std::fs::write(&file, &text).unwrap();
    std::fs::remove_file(dir.join("weights.safetensors")).unwrap();
    let e = ActModel::load(&file).unwrap_err().to_string();
    assert!(e.contains("cannot read"), "{e}");
    // A truncated weights file.
    net.to_tensors()
        .write(&dir.join("weights.safetensors"))
        .unwrap();
    let bytes = std::fs::read(dir.join("weights.safetensors")).unwrap();
    std::fs::write(dir.join("weights.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    let e = ActModel::load(&file).unwrap_err().to_string();
    assert!(e.contains("not a valid safetensors file"), "{e}");
    // NaN in a weight.
    let mut w = TensorWriter::default();
    let names = ActNet::tensor_names(&arch);
    for (n, o, i) in &names {
        let mut v = vec![0.0f32; o * i];
        if n == "den.c_proj" {
            v[5] = f32::NAN;
        }
        w.add(&format!("{n}.weight"), &[*o, *i], &v);
        w.add(&format!("{n}.bias"), &[*o], &vec![0.0; *o]);
    }
    w.write(&dir.join("weights.safetensors")).unwrap();
    let e = ActModel::load(&file).unwrap_err().to_string();
    assert!(
        e.contains("den.c_proj.weight") && e.contains("non-finite"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
