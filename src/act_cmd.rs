//! `daji act …`: DAJI-Act model files.

use std::path::{Path, PathBuf};

use clap::Subcommand;
use daji_control::act::manifest::{ActManifest, RobotSpec, MANIFEST_FORMAT};
use daji_control::act::{ActArch, ActModel, ActNet};
use daji_control::obs::ActObsScales;
use daji_control::policy::PolicyController;
use daji_msgs::JOINT_NAMES;

#[derive(Subcommand)]
pub enum ActCmd {
    /// Write a seeded, UNTRAINED paper-size DAJI-Act model (manifest + safetensors) whose
    /// joint order, default pose, action scale and gains come from a teacher policy config.
    /// For tests, benchmarks and as the starting point of training; never a trained model.
    Init {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value = "configs/policies/holosoma_g1_walk.toml")]
        from_policy: PathBuf,
        /// Random (non-zero) final layers instead of the paper's zero initialisation, so the
        /// untrained network produces non-trivial actions (exercises the safety layer).
        #[arg(long)]
        random_output: bool,
        /// Multiply the teacher's action scale (tests of the limit clamp use a large one).
        #[arg(long, default_value_t = 1.0)]
        scale_factor: f32,
    },
    /// Load a model and print its manifest summary (checks every tensor's shape).
    Info { model: PathBuf },
    /// The model's learned stop: E_ref's latent of the teacher's stand reference, what Act
    /// decodes when its intents stop (`daji train act` writes it; this computes it for a model
    /// and with --write stores it in the manifest).
    StopLatent {
        model: PathBuf,
        /// The walker policy config (the stand reference's gait clock and default pose).
        #[arg(long, default_value = "configs/policies/holosoma_g1_walk.toml")]
        walker: PathBuf,
        #[arg(long)]
        write: bool,
    },
}

pub fn run(cmd: ActCmd) -> anyhow::Result<()> {
    match cmd {
        ActCmd::Init {
            out,
            seed,
            from_policy,
            random_output,
            scale_factor,
        } => {
            let file = init(&out, seed, &from_policy, random_output, scale_factor)?;
            println!("wrote {} (seeded, untrained)", file.display());
            Ok(())
        }
        ActCmd::Info { model } => {
            let m = ActModel::load(&model)?;
            let a = &m.manifest.arch;
            println!("{}", m.describe());
            println!(
                "arch: d_prop {} d_ref {} d_z {} (c = {}), E_prop {:?}, E_ref {:?}, denoiser {}×{} AdaLN, T = {}, {} DDIM steps",
                a.d_prop, a.d_ref, a.d_z, a.d_cond(), a.prop_hidden, a.ref_hidden, a.blocks, a.width,
                a.diffusion_steps, a.sampling_steps
            );
            println!(
                "observation normalisation: {}",
                if m.net.obs_norm().is_some() {
                    "mean/std from the weights file"
                } else {
                    "none (manifest scales only)"
                }
            );
            if !m.manifest.provenance.is_empty() {
                println!("provenance: {}", m.manifest.provenance);
            }
            println!(
                "stop latent: {}",
                if m.manifest.stop_latent.is_some() {
                    "yes (a learned stop when intents end)"
                } else {
                    "none (intents end: the default pose)"
                }
            );
            Ok(())
        }
        ActCmd::StopLatent {
            model,
            walker,
            write,
        } => {
            let mut m = ActModel::load(&model)?;
            let spec = daji_control::policy::PolicySpec::load(&walker)?;
            let (z, spread) = daji_offline::teacher::stop_latent(&mut m, &spec)?;
            let norm = z.iter().map(|v| v * v).sum::<f32>().sqrt();
            println!(
                "stop latent of {}: |z| = {norm:.3}, largest spread over the stand reference {spread:.2e}",
                m.describe()
            );
            if write {
                let manifest = daji_control::act::ActManifest {
                    stop_latent: Some(z),
                    ..m.manifest.clone()
                };
                let dir = m.file.parent().unwrap_or(Path::new("."));
                let f = daji_control::model_file::write_manifest(dir, &manifest)?;
                ActModel::load(&f)?;
                println!("wrote {}", f.display());
            }
            Ok(())
        }
    }
}

/// The seeded model of `daji act init`.
pub fn init(
    out: &Path,
    seed: u64,
    from_policy: &Path,
    random_output: bool,
    scale_factor: f32,
) -> anyhow::Result<PathBuf> {
    let teacher = PolicyController::load(from_policy)?;
    let (kp, kd) = teacher.gains();
    let scale = teacher.action_scale();
    let arch = ActArch::default();
    let net = ActNet::seeded(arch.clone(), seed, !random_output);
    let manifest = ActManifest {
        format: MANIFEST_FORMAT.into(),
        name: format!(
            "daji-act-seeded-{seed}{}",
            if random_output { "-random-output" } else { "" }
        ),
        trained: false,
        weights: "weights.safetensors".into(),
        provenance: format!(
            "UNTRAINED: `daji act init --seed {seed}{}` (Xavier-uniform{}); robot spec from {} ({})",
            if random_output { " --random-output" } else { "" },
            if random_output { ", random final layers" } else { ", zero final modulation and output as in the paper" },
            from_policy.display(),
            teacher.spec.name
        ),
        arch,
        robot: RobotSpec {
            joint_names: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
            default_q: teacher.default_q().to_vec(),
            action_scale: scale.iter().map(|s| s * scale_factor).collect(),
            action_clip: teacher.spec.action_clip as f32,
            kp: kp.to_vec(),
            kd: kd.to_vec(),
            control_hz: teacher.spec.control_hz,
        },
        // The teacher's scales for the same quantities (angular velocity 0.25, joint
        // velocity 0.05).
        obs: ActObsScales {
            ang_vel: 0.25,
            gravity: 1.0,
            joint_pos: 1.0,
            joint_vel: 0.05,
            action: 1.0,
        },
        stop_latent: None,
    };
    ActModel::save(&manifest, &net, out)
}
