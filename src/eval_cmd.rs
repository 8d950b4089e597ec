//! `daji eval`: lockstep rollouts of a graph's controller on its simulated G1, printed as a
//! table and optionally written as JSON / CSV, with an optional GIF of one rollout.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use daji_control::policy::{PolicyController, PolicyParams};
use daji_control::posture::Posture;
use daji_control::posture::PostureParams;
use daji_flow::plan::Switch;
use daji_offline::eval::{rollout, RolloutOptions, RolloutResult, Scenario};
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
    /// out; reported only) or `train`; or a phrasing file of your own (TOML:
    /// `walk_forward = ["go ahead", "march on"]`), reported per phrasing too.
    #[arg(long, default_value = "development", value_parser = daji_offline::phrases::PhrasingSet::parse)]
    pub phrasings: daji_offline::phrases::PhrasingSet,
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
    /// How DAJI-Flow switches instructions (immediate or boundary) instead of the graph's.
    #[arg(long, value_parser = Switch::parse)]
    pub switch: Option<Switch>,
    /// An immediate switch hands over this long (robot time) after the instruction: the
    /// deployed generator's latency on the target CPU (the flow node measures its own).
    #[arg(long, default_value_t = 100.0)]
    pub switch_reach_ms: f64,
    /// An immediate switch fades the new chunk in over this many latents of the plan it
    /// replaces instead of the graph's `switch_blend`.
    #[arg(long)]
    pub switch_blend: Option<usize>,
    /// Evaluates DAJI-Flow + DAJI-Act with immediate switching (unblended, and blended over
    /// --switch-blend latents when given) and with boundary switching, and the composite
    /// teacher, on the same rollouts, and compares their switches.
    #[arg(long, requires = "behaviours", conflicts_with_all = ["teacher", "switch"])]
    pub compare_switch: bool,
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

/// The composite teacher of --walker (and --sidestep-walker).
fn composite_teacher(
    a: &EvalArgs,
    cfg: &daji_sim::SimConfig,
) -> anyhow::Result<daji_offline::teacher::CompositeTeacher> {
    let probe = G1Sim::new(cfg, Path::new("."))?;
    daji_offline::teacher::CompositeTeacher::load_with(&a.walker, a.sidestep().as_ref(), &probe)
}

/// Behaviour references, built with the composite teacher's gait clock, and that teacher.
fn behaviour_scenarios(
    a: &EvalArgs,
    cfg: &daji_sim::SimConfig,
    list: &str,
) -> anyhow::Result<(Vec<Scenario>, daji_offline::teacher::CompositeTeacher)> {
    use daji_offline::teacher::{behaviour, Script, BEHAVIOURS};
    let teacher = composite_teacher(a, cfg)?;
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
        return Ok((vec![sc], teacher));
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
        return Ok((scenarios, teacher));
    }
    let names: Vec<&str> = match (list, &a.phrasings) {
        // A phrasing file evaluates the behaviours it has phrasings for.
        ("all", p @ daji_offline::phrases::PhrasingSet::File { .. }) => p.behaviours(),
        ("all", _) => BEHAVIOURS.iter().map(|b| b.name).collect(),
        _ => list.split(',').map(str::trim).collect(),
    };
    if let daji_offline::phrases::PhrasingSet::File { path, .. } = &a.phrasings {
        if let Some(n) = names.iter().find(|n| a.phrasings.phrasings(n).is_empty()) {
            anyhow::bail!("{path} has no phrasings for {n} (give --behaviours the ones it has)");
        }
    }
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
    Ok((scenarios, teacher))
}

/// The composite teacher (--teacher), or the graph's act node fed DAJI-Flow's latents (a flow
/// node in the graph; `switch` overrides its switch rule) or E_ref latents.
fn behaviour_controller(
    a: &EvalArgs,
    graph: &Graph,
    teacher: daji_offline::teacher::CompositeTeacher,
    switch: Option<Switch>,
    blend: Option<usize>,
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
                a.phrasings.clone(),
                fp.seed,
                switch.or(a.switch).unwrap_or(fp.switch),
                (a.switch_reach_ms * 1e6).round() as u64,
                blend.unwrap_or(a.switch_blend.unwrap_or(fp.switch_blend)),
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
    anyhow::ensure!(
        a.switch_reach_ms.is_finite() && a.switch_reach_ms > 0.0,
        "--switch-reach-ms must be > 0, found {}",
        a.switch_reach_ms
    );
    anyhow::ensure!(
        a.seeds > 0 && a.seconds > 0.0,
        "--seeds > 0 and --seconds > 0"
    );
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
    let opts = RolloutOptions {
        seconds: a.seconds,
        ..Default::default()
    };
    if a.compare_switch {
        return compare_switch(a, &graph, &cfg, &opts);
    }
    let (scenarios, mut ctl): (Vec<Scenario>, Box<dyn Evaluated>) = match &a.behaviours {
        Some(list) => {
            let (sc, teacher) = behaviour_scenarios(a, &cfg, list)?;
            (sc, behaviour_controller(a, &graph, teacher, None, None)?)
        }
        None => (
            velocity_scenarios(a)?,
            controller(&graph, a.node.as_deref())?,
        ),
    };
    let results = evaluate(a, &cfg, &opts, &scenarios, ctl.as_mut(), a.video.as_deref())?;
    crate::eval_report::print(&results);
    crate::eval_report::write(
        a.json.as_deref(),
        a.csv.as_deref(),
        &ctl.name(),
        &a.graph,
        &results,
    )
}

/// DAJI with immediate switching, with boundary switching, and the composite teacher, on the
/// same behaviour scripts and seeds.
fn compare_switch(
    a: &EvalArgs,
    graph: &Graph,
    cfg: &daji_sim::SimConfig,
    opts: &RolloutOptions,
) -> anyhow::Result<()> {
    let list = a.behaviours.as_deref().unwrap_or("random:10");
    let (scenarios, teacher) = behaviour_scenarios(a, cfg, list)?;
    anyhow::ensure!(
        graph.config.nodes.iter().any(|n| n.kind == "flow"),
        "{}: --compare-switch needs a flow node in the graph",
        graph.file.display()
    );
    let reach = a.switch_reach_ms;
    let mut ctls: Vec<(String, Box<dyn Evaluated>)> = vec![(
        format!("DAJI, immediate switch ({reach} ms)"),
        behaviour_controller(a, graph, teacher, Some(Switch::Immediate), Some(0))?,
    )];
    if let Some(n) = a.switch_blend.filter(|n| *n > 0) {
        ctls.push((
            format!("DAJI, immediate ({reach} ms), blend {n}"),
            behaviour_controller(
                a,
                graph,
                composite_teacher(a, cfg)?,
                Some(Switch::Immediate),
                Some(n),
            )?,
        ));
    }
    ctls.push((
        "DAJI, boundary switch".into(),
        behaviour_controller(
            a,
            graph,
            composite_teacher(a, cfg)?,
            Some(Switch::Boundary),
            Some(0),
        )?,
    ));
    ctls.push((
        "composite teacher".into(),
        Box::new(composite_teacher(a, cfg)?),
    ));
    let mut rows = Vec::new();
    let mut all = Vec::new();
    for (i, (label, ctl)) in ctls.iter_mut().enumerate() {
        let video = if i == 0 { a.video.as_deref() } else { None };
        let results = evaluate(a, cfg, opts, &scenarios, ctl.as_mut(), video)?;
        crate::eval_report::print(&results);
        all.extend(results.iter().cloned().map(|mut r| {
            r.scenario = format!("{i}:{}", r.scenario);
            r
        }));
        rows.push((label.clone(), results));
    }
    crate::eval_report::print_switch_comparison(&rows);
    let names: Vec<String> = ctls.iter().map(|(_, c)| c.name()).collect();
    crate::eval_report::write(
        a.json.as_deref(),
        a.csv.as_deref(),
        &names.join(" | "),
        &a.graph,
        &all,
    )
}

/// Every scenario × seed with `ctl`; a GIF of the first rollout to `video`.
fn evaluate(
    a: &EvalArgs,
    cfg: &daji_sim::SimConfig,
    opts: &RolloutOptions,
    scenarios: &[Scenario],
    ctl: &mut dyn Evaluated,
    video: Option<&Path>,
) -> anyhow::Result<Vec<RolloutResult>> {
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
                if let Some(v) = video {
                    let s = G1Sim::new(cfg, Path::new("."))?;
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
            let r = rollout(cfg, Path::new("."), ctl, sc, seed, opts, &mut |s| {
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
            })?;
            if let Some(e) = video_err {
                return Err(e.into());
            }
            if let (Some(v), Some((_, g, _))) = (video, &frames) {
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
    Ok(results)
}
