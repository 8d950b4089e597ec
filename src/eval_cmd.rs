//! `daji eval`: lockstep rollouts of a graph's controller on its simulated G1, printed as a
//! table and optionally written as JSON / CSV, with an optional GIF of one rollout.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use daji_control::policy::{PolicyController, PolicyParams};
use daji_control::posture::Posture;
use daji_control::posture::PostureParams;
use daji_offline::eval::{rollout, summarize, RolloutOptions, RolloutResult, Scenario, Summary};
use daji_offline::evaluated::Evaluated;
use daji_runtime::config::{parse_params, Graph};
use daji_sim::{G1Sim, GifWriter, PushConfig, Renderer};

// `daji eval`'s arguments (its help text is the variant's doc comment in main.rs).
#[derive(clap::Args)]
pub struct EvalArgs {
    #[arg(default_value = "configs/teacher-walk.toml")]
    pub graph: PathBuf,
    /// Controller node of the graph (default: its onnx-policy or posture node).
    #[arg(long)]
    pub node: Option<String>,
    /// Comma-separated: stand, forward, backward, turn, circle, sidestep, switch, or
    /// vel:VX:VY:YAW for a constant command (m/s, m/s, rad/s).
    #[arg(long, default_value = "stand,forward,backward,turn,circle")]
    pub scenarios: String,
    #[arg(long, default_value_t = 5)]
    pub seeds: u64,
    #[arg(long, default_value_t = 20.0)]
    pub seconds: f64,
    /// Initial joint noise, ± rad (seeded).
    #[arg(long, default_value_t = 0.05)]
    pub noise: f64,
    /// Pushes: INTERVAL_S:MAX_VELOCITY (m/s), e.g. 5:0.5.
    #[arg(long)]
    pub push: Option<String>,
    #[arg(long)]
    pub json: Option<PathBuf>,
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// GIF of the first scenario's first rollout.
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// Behaviour references instead of velocity scenarios: `all`, a comma-separated list
    /// (stand, walk_forward, wave_right, …; `daji train behaviours`), `random:N` (N
    /// random switch sequences, a behaviour every 3–8 s, as in training), or `seq:A,B,…`
    /// (one sequence, a behaviour every --switch-every s). The act node is fed E_ref
    /// latents of the references, or, when the graph has a flow node, DAJI-Flow's latents
    /// for the behaviours' phrasings; with --teacher the composite teacher runs.
    #[arg(long)]
    pub behaviours: Option<String>,
    /// Evaluate the composite teacher (walker + scripted arms) on the behaviours.
    #[arg(long, requires = "behaviours")]
    pub teacher: bool,
    /// The walker policy of the composite teacher (also the gait clock of references).
    #[arg(long, default_value = "configs/policies/holosoma_g1_walk.toml")]
    pub walker: PathBuf,
    /// With --teacher: a second walker that labels the pure sidesteps, as in
    /// `daji train act --sidestep-walker`.
    #[arg(long, requires = "teacher")]
    pub sidestep_walker: Option<PathBuf>,
    /// The sidestep walker's lateral command is the behaviour's times this.
    #[arg(long, requires = "sidestep_walker", default_value_t = 2.0)]
    pub sidestep_gain: f64,
    /// With a flow node in the graph, DAJI-Flow drives the act node from instructions:
    /// the behaviours' phrasings from data/phrases/: `development` (held out; the recipe
    /// was tuned on it), `validation` (held out; choices are made on it), `test` (held
    /// out; reported only) or `train`.
    #[arg(long, default_value = "development", value_parser = daji_offline::phrases::Split::parse)]
    pub phrasings: daji_offline::phrases::Split,
    /// With --behaviours random:N: a new behaviour every this many seconds (streaming
    /// instruction switches) instead of every 3–8 s; with seq: its period (5 s).
    #[arg(long, requires = "behaviours")]
    pub switch_every: Option<f64>,
    /// Evaluate this DAJI-Flow model in place of the graph's (e.g. an ablation).
    #[arg(long)]
    pub flow_model: Option<PathBuf>,
    /// DAJI-Flow's classifier-free guidance weight (1: unguided) instead of the model's.
    #[arg(long)]
    pub guidance: Option<f64>,
}

impl EvalArgs {
    /// With `teacher`: the walker that labels the pure sidesteps.
    fn sidestep(&self) -> Option<daji_offline::teacher::SidestepTeacher> {
        self.sidestep_walker
            .clone()
            .map(|walker| daji_offline::teacher::SidestepTeacher {
                walker,
                lateral_gain: self.sidestep_gain,
            })
    }
}

fn controller(graph: &Graph, name: Option<&str>) -> anyhow::Result<Box<dyn Evaluated>> {
    let (index, node) = graph
        .config
        .nodes
        .iter()
        .enumerate()
        .find(|(_, n)| match name {
            Some(x) => n.name == x,
            None => ["onnx-policy", "posture", "act"].contains(&n.kind.as_str()),
        })
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: no controller node {}",
                graph.file.display(),
                name.unwrap_or("(onnx-policy, posture or act)")
            )
        })?;
    let base = graph.file.parent().unwrap_or(Path::new("."));
    Ok(match node.kind.as_str() {
        "onnx-policy" => {
            let p: PolicyParams = parse_params(&graph.file, index, &node.params)?;
            Box::new(PolicyController::load(&base.join(&p.policy))?)
        }
        "posture" => Box::new(Posture::new(parse_params::<PostureParams>(
            &graph.file,
            index,
            &node.params,
        )?)),
        "act" => {
            // Its latents come from the graph's intent-script node, run in process.
            let (si, sn) = graph
                .config
                .nodes
                .iter()
                .enumerate()
                .find(|(_, n)| n.kind == "intent-script")
                .ok_or_else(|| {
                    anyhow::anyhow!(
                        "{}: evaluating an act node needs an intent-script node for its latents",
                        graph.file.display()
                    )
                })?;
            let script = parse_params(&graph.file, si, &sn.params)
                .map_err(|e| anyhow::anyhow!("{e} (node {})", sn.name))?;
            let params = parse_params(&graph.file, index, &node.params)?;
            let act = daji_control::act::ActController::load(params, base)?;
            Box::new(daji_offline::intent_script::ScriptedAct::new(
                act, script, base,
            )?)
        }
        k => anyhow::bail!(
            "node {} is a {k}, which daji eval cannot drive (onnx-policy, posture or act)",
            node.name
        ),
    })
}

fn velocity_scenarios(a: &EvalArgs) -> anyhow::Result<Vec<Scenario>> {
    a.scenarios
        .split(',')
        .map(|s| {
            let s = s.trim();
            if let Some(v) = s.strip_prefix("vel:") {
                return constant_command(s, v);
            }
            Scenario::builtin(s).ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown scenario {s:?}; expected one of {} or vel:VX:VY:YAW",
                    Scenario::BUILTIN.join(", ")
                )
            })
        })
        .collect()
}

/// `vel:VX:VY:YAW`: a constant velocity command, each part a finite number.
fn constant_command(name: &str, parts: &str) -> anyhow::Result<Scenario> {
    let v: Vec<f64> = parts
        .split(':')
        .map(|p| p.trim().parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .filter(|v: &Vec<f64>| v.len() == 3)
        .ok_or_else(|| {
            anyhow::anyhow!("scenario {name:?}: expected vel:VX:VY:YAW with three finite numbers")
        })?;
    Ok(Scenario::constant(name, [v[0], v[1], v[2]]))
}

/// Behaviour references (built with the composite teacher's gait clock) and the controller
/// that follows them: the composite teacher, or the graph's act node with E_ref latents.
fn behaviour_scenarios(
    a: &EvalArgs,
    graph: &Graph,
    cfg: &daji_sim::SimConfig,
    list: &str,
) -> anyhow::Result<(Vec<Scenario>, Box<dyn Evaluated>)> {
    use daji_offline::teacher::{behaviour, CompositeTeacher, Script, BEHAVIOURS};
    let probe = G1Sim::new(cfg, Path::new("."))?;
    let teacher = CompositeTeacher::load_with(&a.walker, a.sidestep().as_ref(), &probe)?;
    let dt = 1.0 / teacher.walker.spec.control_hz;
    let ticks = (a.seconds / dt).round() as usize;
    if let Some(seq) = list.strip_prefix("seq:") {
        // One scripted instruction sequence: these behaviours in order, each for
        // --switch-every seconds (5 by default).
        let period = a.switch_every.unwrap_or(5.0);
        let mut segments = Vec::new();
        for (i, n) in seq.split(',').map(str::trim).enumerate() {
            let b =
                behaviour(n).ok_or_else(|| anyhow::anyhow!("unknown behaviour {n:?} in seq:"))?;
            segments.push((i as f64 * period, b));
        }
        anyhow::ensure!(!segments.is_empty(), "seq: names no behaviour");
        let script = Script { segments };
        let sc = Scenario::from_reference("sequence", Arc::new(teacher.reference(script, ticks)));
        return Ok((vec![sc], behaviour_controller(a, graph, teacher)?));
    }
    if let Some(n) = list.strip_prefix("random:") {
        // Random switch sequences, as in training (a behaviour every 3–8 s), seeded by index.
        let n: u64 = n.parse().map_err(|_| {
            anyhow::anyhow!("--behaviours random:N: N must be a count, found {n:?}")
        })?;
        let scenarios = (0..n)
            .map(|i| {
                let mut rng = daji_msgs::Rng::new(0x5EED_0000 + i);
                let script = match a.switch_every {
                    Some(p) => Script::every(&mut rng, a.seconds, p),
                    None => Script::random(&mut rng, a.seconds),
                };
                Scenario::from_reference(
                    &format!("random{i}"),
                    Arc::new(teacher.reference(script, ticks)),
                )
            })
            .collect();
        return Ok((scenarios, behaviour_controller(a, graph, teacher)?));
    }
    let names: Vec<&str> = if list == "all" {
        BEHAVIOURS.iter().map(|b| b.name).collect()
    } else {
        list.split(',').map(str::trim).collect()
    };
    let scenarios = names
        .iter()
        .map(|n| {
            let b = behaviour(n).ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown behaviour {n:?}; expected all or one of {}",
                    BEHAVIOURS
                        .iter()
                        .map(|b| b.name)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })?;
            Ok(Scenario::from_reference(
                n,
                Arc::new(teacher.reference(Script::constant(b), ticks)),
            ))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((scenarios, behaviour_controller(a, graph, teacher)?))
}

/// The composite teacher (--teacher), or the graph's act node fed E_ref latents.
fn behaviour_controller(
    a: &EvalArgs,
    graph: &Graph,
    teacher: daji_offline::teacher::CompositeTeacher,
) -> anyhow::Result<Box<dyn Evaluated>> {
    use daji_offline::teacher::ReferenceAct;
    let ctl: Box<dyn Evaluated> = if a.teacher {
        Box::new(teacher)
    } else {
        let (index, node) = graph
            .config
            .nodes
            .iter()
            .enumerate()
            .find(|(_, n)| match a.node.as_deref() {
                Some(x) => n.name == x,
                None => n.kind == "act",
            })
            .ok_or_else(|| {
                anyhow::anyhow!(
                    "{}: no act node to evaluate on behaviours (or pass --teacher)",
                    graph.file.display()
                )
            })?;
        anyhow::ensure!(
            node.kind == "act",
            "node {} is a {}; behaviour evaluation drives an act node or --teacher",
            node.name,
            node.kind
        );
        let params = parse_params(&graph.file, index, &node.params)?;
        let base = graph.file.parent().unwrap_or(Path::new("."));
        let act = daji_control::act::ActController::load(params, base)?;
        let flow = graph
            .config
            .nodes
            .iter()
            .enumerate()
            .find(|(_, n)| n.kind == "flow");
        if let Some((fi, fnode)) = flow {
            // DAJI-Flow generates the latents from the behaviours' phrasings.
            let mut fp: daji_flow::FlowParams = parse_params(&graph.file, fi, &fnode.params)?;
            if let Some(m) = &a.flow_model {
                // Relative to the working directory, as a command-line path.
                fp.model = std::path::absolute(m)?;
            }
            if a.guidance.is_some() {
                fp.guidance = a.guidance;
            }
            let gen = daji_flow::FlowGenerator::load(&fp, base)?;
            Box::new(daji_offline::flow_act::FlowAct::new(
                act,
                gen,
                a.phrasings,
                fp.seed,
            ))
        } else {
            anyhow::ensure!(
                act.model.manifest.arch.d_ref == daji_offline::teacher::REF_DIM,
                "{}: arch.d_ref is {}, not the composite teacher's o_ref ({}): not a distilled model",
                act.model.file.display(),
                act.model.manifest.arch.d_ref,
                daji_offline::teacher::REF_DIM
            );
            Box::new(ReferenceAct::new(act))
        }
    };
    Ok(ctl)
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    if let Some(p) = a.switch_every {
        anyhow::ensure!(
            p.is_finite() && p > 0.0,
            "--switch-every must be > 0 s, found {p}"
        );
    }
    let graph = Graph::load(&a.graph, &daji_nodes::check_node)?;
    let mut cfg = daji_sim::node::graph_sim_config(&graph, None)?;
    cfg.initial_q_noise = a.noise;
    if let Some(p) = &a.push {
        let (i, v) = p.split_once(':').ok_or_else(|| {
            anyhow::anyhow!("--push: expected INTERVAL_S:MAX_VELOCITY, found {p:?}")
        })?;
        cfg.push = Some(PushConfig {
            interval_s: i.parse()?,
            max_velocity: v.parse()?,
        });
    }
    let (scenarios, mut ctl): (Vec<Scenario>, Box<dyn Evaluated>) = match &a.behaviours {
        Some(list) => behaviour_scenarios(a, &graph, &cfg, list)?,
        None => (
            velocity_scenarios(a)?,
            controller(&graph, a.node.as_deref())?,
        ),
    };
    anyhow::ensure!(
        a.seeds > 0 && a.seconds > 0.0,
        "--seeds > 0 and --seconds > 0"
    );
    let opts = RolloutOptions {
        seconds: a.seconds,
        ..Default::default()
    };
    println!(
        "eval: {} on {}, {} scenario(s) × {} seed(s) × {} s, lockstep, initial joint noise ±{} rad{}",
        ctl.name(),
        a.graph.display(),
        scenarios.len(),
        a.seeds,
        a.seconds,
        a.noise,
        cfg.push.as_ref().map_or(String::new(), |p| format!(", pushes ±{} m/s every {} s", p.max_velocity, p.interval_s))
    );
    let mut results: Vec<RolloutResult> = Vec::new();
    for (si, sc) in scenarios.iter().enumerate() {
        for seed in 0..a.seeds {
            let mut frames: Option<(Renderer, GifWriter, u64)> = None;
            if si == 0 && seed == 0 {
                if let Some(v) = &a.video {
                    let s = G1Sim::new(&cfg, Path::new("."))?;
                    let r = Renderer::new(
                        Arc::clone(s.model()),
                        s.map().clone(),
                        320,
                        240,
                        cfg.initial_height,
                    )?;
                    frames = Some((r, GifWriter::create(v, 320, 240, 10.0)?, 0));
                }
            }
            let mut video_err = None;
            let r = rollout(
                &cfg,
                Path::new("."),
                ctl.as_mut(),
                sc,
                seed,
                &opts,
                &mut |s| {
                    if let Some((r, g, n)) = frames.as_mut() {
                        if *n % 5 == 0 && video_err.is_none() {
                            if let Err(e) = r
                                .render(s)
                                .map(|rgb| rgb.to_vec())
                                .and_then(|rgb| g.add(&rgb))
                            {
                                video_err = Some(e);
                            }
                        }
                        *n += 1;
                    }
                },
            )?;
            if let Some(e) = video_err {
                return Err(e.into());
            }
            if let (Some(v), Some((_, g, _))) = (&a.video, &frames) {
                println!(
                    "video of {} seed 0: {} ({} frames)",
                    sc.name,
                    v.display(),
                    g.frames()
                );
            }
            results.push(r);
        }
    }
    let table = summarize(&results);
    println!(
        "{:<9} {:>4} {:>6} {:>6} {:>20} {:>20} {:>8} {:>8} {:>15} {:>15}",
        "scenario",
        "n",
        "succ%",
        "fall%",
        "cmd vx/vy/yaw",
        "got vx/vy/yaw",
        "PJ",
        "MJ",
        "switch PJ/MJ",
        "lat p50/p99 µs"
    );
    for s in &table {
        let v3 = |v: [f64; 3]| format!("{:+.2}/{:+.2}/{:+.2}", v[0], v[1], v[2]);
        let sw = match (s.switch_peak_jerk, s.switch_mean_jerk) {
            (Some(p), Some(m)) => format!("{p:.4}/{m:.4}"),
            _ => "—".into(),
        };
        println!(
            "{:<9} {:>4} {:>6.0} {:>6.0} {:>20} {:>20} {:>8.4} {:>8.4} {:>15} {:>15}",
            s.scenario,
            s.rollouts,
            s.success_pct,
            s.fall_pct,
            v3(s.commanded),
            s.achieved.map_or("—".to_string(), v3),
            s.peak_jerk,
            s.mean_jerk,
            sw,
            format!("{:.1}/{:.1}", s.latency_p50_us, s.latency_p99_us)
        );
    }
    for s in &table {
        if let (Some(j), Some(m)) = (s.joint_error_rad, s.local_mpjpe_m) {
            println!(
                "{:<9} tracking: mean joint error {j:.3} rad, local MPJPE {:.1} mm",
                s.scenario,
                m * 1e3
            );
        }
    }
    let behaviours = table
        .iter()
        .any(|s| s.arm_error_rad.is_some() || s.velocity_error.is_some());
    if behaviours {
        println!(
            "{:<15} {:>6} {:>6} {:>10} {:>10} {:>7}",
            "behaviour", "succ%", "acc%", "vel err", "arm err", "hand r"
        );
        for s in &table {
            let o =
                |v: Option<f64>, u: &str| v.map_or("—".to_string(), |x| format!("{x:.3} {u}"));
            println!(
                "{:<15} {:>6.0} {:>6} {:>10} {:>10} {:>7}",
                s.scenario,
                s.success_pct,
                s.accuracy_pct
                    .map_or("—".to_string(), |x| format!("{x:.0}")),
                o(s.velocity_error, ""),
                o(s.arm_error_rad, "rad"),
                s.hand_correlation
                    .map_or("—".to_string(), |x| format!("{x:.2}"))
            );
        }
        let all = summarize_all(&results);
        println!(
            "all behaviours: {} rollouts, success {:.1}%, fall {:.1}%, accuracy {}, velocity error {:.3}, arm error {:.3} rad, PJ {:.4} MJ {:.4}, switch PJ {} MJ {}, latency p50 {:.1} µs p99 {:.1} µs",
            all.rollouts, all.success_pct, all.fall_pct,
            all.accuracy_pct.map_or("—".to_string(), |x| format!("{x:.1}%")),
            all.velocity_error.unwrap_or(f64::NAN),
            all.arm_error_rad.unwrap_or(f64::NAN), all.peak_jerk, all.mean_jerk,
            all.switch_peak_jerk.map_or("—".to_string(), |x| format!("{x:.4}")),
            all.switch_mean_jerk.map_or("—".to_string(), |x| format!("{x:.4}")),
            all.latency_p50_us, all.latency_p99_us
        );
        if let Some(acc) = all.accuracy_pct {
            println!(
                "(accuracy: no fall; walking within ±{:.0} % of each nominal velocity component with its sign, zero components within ±{} m/s or rad/s; gestures: hand-trajectory correlation ≥ {} at the best lag within ±1 s) → {acc:.1}%",
                daji_offline::eval::VELOCITY_TOLERANCE * 100.0,
                daji_offline::eval::ZERO_TOLERANCE,
                daji_offline::eval::HAND_CORRELATION_MIN
            );
        }
    }
    println!("(velocities from t ≥ 3 s after each command change, heading frame; jerk in rad/tick³ on joint positions after t = 3 s, switch jerk within ±0.5 s of command changes; fall: pelvis < 0.5 m or gravity z > −0.8)");
    if let Some(p) = &a.json {
        let doc = serde_json::json!({ "controller": ctl.name(), "graph": a.graph, "summary": table, "all": summarize_all(&results), "rollouts": results });
        std::fs::write(p, serde_json::to_string_pretty(&doc)?)?;
        println!("wrote {}", p.display());
    }
    if let Some(p) = &a.csv {
        let mut out = String::from("scenario,seed,fell,fall_time_s,cmd_vx,cmd_vy,cmd_yaw,vx,vy,yaw,peak_jerk,mean_jerk,switch_peak_jerk,switch_mean_jerk,joint_error_rad,local_mpjpe_m,latency_p50_us,latency_p99_us\n");
        for r in &results {
            let o = |v: Option<f64>| v.map_or(String::new(), |x| x.to_string());
            out += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                r.scenario,
                r.seed,
                r.fell,
                o(r.fall_time_s),
                r.commanded[0],
                r.commanded[1],
                r.commanded[2],
                o(r.achieved.map(|a| a[0])),
                o(r.achieved.map(|a| a[1])),
                o(r.achieved.map(|a| a[2])),
                r.peak_jerk,
                r.mean_jerk,
                o(r.switch_peak_jerk),
                o(r.switch_mean_jerk),
                o(r.joint_error_rad),
                o(r.local_mpjpe_m),
                r.latency_p50_us,
                r.latency_p99_us
            );
        }
        std::fs::write(p, out)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// One summary over every rollout (the Table 1 row).
fn summarize_all(results: &[RolloutResult]) -> Summary {
    let mut all: Vec<RolloutResult> = results.to_vec();
    for r in &mut all {
        r.scenario = "all".into();
    }
    summarize(&all).remove(0)
}
