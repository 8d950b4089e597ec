//! DAJI-Act as a real process (`daji launch` of an `act` node) driven over iceoryx2 by the
//! test, which plays the robot: it publishes states, chunks and e-stops and sees exactly the
//! commands that would reach the sim. Weights are seeded and UNTRAINED (`daji act init`).

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;
use daji_control::act::ActModel;
use daji_msgs::{
    CommandMode, EStop, ExecutedIntent, IntentChunk, JointCommand, Message, RobotState, CHUNK_LEN,
    NUM_JOINTS,
};
use daji_runtime::transport::{topics, Publisher, Subscriber, Transport};

const DT: u64 = 20_000_000;

struct Rig {
    run: Launched,
    states: Publisher<RobotState>,
    chunks: Publisher<IntentChunk>,
    estop: Publisher<EStop>,
    commands: Subscriber<JointCommand>,
    executed: Subscriber<ExecutedIntent>,
    default_q: [f32; NUM_JOINTS],
    _t: Transport,
    _clean: CleanGraph,
}

impl Rig {
    /// An `act` graph (per-state trigger) plus `extra` nodes; the test is the robot.
    fn start(tag: &str, model: &Path, params: &str, extra: &str) -> Self {
        let graph = unique_graph(tag);
        let clean = CleanGraph(graph.clone());
        let text = format!(
            "[graph]\nname = \"{graph}\"\nexternal = [\"robot_state\", \"intent_chunk\"]\n[[node]]\nname = \"act\"\nkind = \"act\"\nrespawn = \"never\"\nparams = {{ model = \"{}\", urdf = \"{}\", trigger = \"state\"{params} }}\n{extra}",
            model.display(),
            g1_urdf().display()
        );
        let file = write_graph(&graph, &text);
        let t = Transport::new(&graph, "test-robot").unwrap();
        let rig = Rig {
            states: t.publisher(topics::ROBOT_STATE).unwrap(),
            chunks: t.publisher(topics::INTENT_CHUNK).unwrap(),
            estop: t.publisher(topics::ESTOP).unwrap(),
            commands: t.subscriber(topics::JOINT_COMMAND).unwrap(),
            executed: t.subscriber(topics::EXECUTED_INTENT).unwrap(),
            default_q: ActModel::load(model).unwrap().manifest.robot.default_q[..]
                .try_into()
                .unwrap(),
            run: Launched::start(&file, &[]),
            _t: t,
            _clean: clean,
        };
        let mut rig = rig;
        assert!(
            rig.run
                .wait_for("trigger,", Duration::from_secs(30))
                .is_some(),
            "act did not start:\n{}",
            rig.run.output()
        );
        // Let the act process' subscribers connect to our publishers.
        std::thread::sleep(Duration::from_millis(300));
        rig.states.update_connections().unwrap();
        rig.chunks.update_connections().unwrap();
        rig.estop.update_connections().unwrap();
        rig
    }

    /// A standing state at tick k (the model's default pose).
    fn state(&self, k: u64) -> RobotState {
        let mut s = RobotState::zeroed();
        s.tick = k;
        s.robot_time_ns = k * DT;
        s.imu.quat_wxyz = [1.0, 0.0, 0.0, 0.0];
        s.joints.q = self.default_q;
        s
    }

    fn chunk(&self, index: u64, first_tick: u64, value: f32) -> IntentChunk {
        let mut c = IntentChunk::zeroed();
        c.chunk_index = index;
        c.first_frame_ns = first_tick * DT;
        for (k, row) in c.latents.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = value * (((k * 7 + j) % 13) as f32 / 6.0 - 1.0);
            }
        }
        c
    }

    /// The next command (any tick), within `timeout`.
    fn next_command(&self, timeout: Duration) -> Option<JointCommand> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Ok(Some(c)) = self.commands.receive() {
                return Some(*c);
            }
            let left = deadline.checked_duration_since(Instant::now())?;
            self.commands.wait(left.min(Duration::from_millis(20)));
        }
    }

    /// Publishes state k and returns the command answering it and its ExecutedIntent.
    fn step(&self, s: &RobotState) -> (JointCommand, ExecutedIntent) {
        self.states.publish(s).unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        let cmd = loop {
            let c = self
                .next_command(Duration::from_secs(10))
                .expect("a command for every state");
            if c.state_tick == s.tick && c.mode == CommandMode::Normal as u32 {
                break c;
            }
            assert!(Instant::now() < deadline, "no command for tick {}", s.tick);
        };
        let exec = loop {
            match self.executed.receive().unwrap() {
                Some(e) if e.tick == s.tick && e.source != 3 => break *e,
                Some(_) => {}
                None => {
                    assert!(
                        Instant::now() < deadline,
                        "no ExecutedIntent for tick {}",
                        s.tick
                    );
                    self.executed.wait(Duration::from_millis(20));
                }
            }
        };
        (cmd, exec)
    }

    fn stop(mut self) -> String {
        self.run.signal(libc::SIGINT);
        let code = self.run.wait_exit(Duration::from_secs(20));
        let out = self.run.output();
        assert_eq!(code, Some(0), "{out}");
        out
    }
}

#[test]
fn a_nan_chunk_is_refused_and_never_reaches_a_motor() {
    let m = init_model("act", "nan", &["--random-output"]);
    let rig = Rig::start("actnan", &m, "", "");
    let mut bad = rig.chunk(0, 0, 1.0);
    bad.latents[3][5] = f32::NAN;
    rig.chunks.publish(&bad).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    for k in 0..5 {
        let (c, e) = rig.step(&rig.state(k));
        assert_eq!(e.source, 2, "tick {k}: no latent (the chunk was refused)");
        // Standing at the default pose, which is where the robot is: exactly the default.
        for i in 0..NUM_JOINTS {
            assert_eq!(c.motors[i].q, rig.default_q[i], "tick {k} joint {i}");
        }
    }
    rig.chunks.publish(&rig.chunk(1, 0, 1.0)).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    for k in 5..10 {
        let (c, e) = rig.step(&rig.state(k));
        assert!(c.is_valid());
        assert_eq!((e.source, e.chunk_index, e.frame), (0, 1, k as u32));
    }
    let out = rig.stop();
    assert!(
        out.contains("intent chunk 0")
            && out.contains("rejected")
            && out.contains("latent 3 value 5"),
        "{out}"
    );
    assert!(out.contains("1 chunks refused"), "{out}");
}

#[test]
fn stale_intent_holds_the_last_latent_for_the_grace_period_then_stands() {
    let m = init_model("act", "stale-intent", &["--random-output"]);
    let rig = Rig::start("actstalei", &m, ", intent_grace_ms = 100", "");
    rig.chunks.publish(&rig.chunk(0, 0, 1.0)).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let mut last: Option<JointCommand> = None;
    let max_step = 10.0 * 0.02 + 1e-5;
    let mut reached = None;
    for k in 0..60u64 {
        let (c, e) = rig.step(&rig.state(k));
        let want = match k {
            0..=14 => 0,  // frames of the chunk
            15..=19 => 1, // ≤ 100 ms after its last frame: held
            _ => 2,       // then standing
        };
        assert_eq!(e.source, want, "tick {k}");
        if (15..=19).contains(&k) {
            assert_eq!((e.chunk_index, e.frame), (0, 14), "the last latent is held");
        }
        if let Some(p) = last {
            for i in 0..NUM_JOINTS {
                assert!(
                    (c.motors[i].q - p.motors[i].q).abs() <= max_step,
                    "tick {k} joint {i}"
                );
            }
        }
        if k >= 20
            && reached.is_none()
            && (0..NUM_JOINTS).all(|i| c.motors[i].q == rig.default_q[i])
        {
            reached = Some(k);
        }
        last = Some(c);
    }
    assert!(
        reached.is_some(),
        "standing target reached (rate limited) within 40 ticks"
    );
    rig.stop();
}

#[test]
fn stale_or_broken_state_gives_damping_and_estop_latches_within_one_tick() {
    let m = init_model("act", "stale-state", &["--random-output"]);
    let rig = Rig::start(
        "actstales",
        &m,
        ", state_timeout_ms = 100, damping_kd = 3.0",
        "",
    );
    rig.chunks.publish(&rig.chunk(0, 0, 1.0)).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    for k in 0..5 {
        rig.step(&rig.state(k));
    }
    // Stop sending states: damping for tick 4 arrives after the timeout.
    let t0 = Instant::now();
    let c = rig.next_command(Duration::from_secs(5)).expect("damping");
    assert!(
        t0.elapsed() >= Duration::from_millis(80),
        "not before the timeout"
    );
    assert_eq!(c.mode(), Some(CommandMode::Damping));
    assert_eq!(c.state_tick, 4);
    for m in &c.motors {
        assert_eq!((m.q, m.dq, m.kp, m.kd, m.tau), (0.0, 0.0, 0.0, 3.0, 0.0));
    }
    // States again: normal commands.
    while rig.commands.receive().unwrap().is_some() {}
    let (c, e) = rig.step(&rig.state(5));
    assert_eq!((c.mode(), e.source), (Some(CommandMode::Normal), 0));
    // A non-finite state: damping for that tick, exactly.
    let mut s = rig.state(6);
    s.joints.dq[7] = f32::NAN;
    rig.states.publish(&s).unwrap();
    let c = rig.next_command(Duration::from_secs(5)).unwrap();
    assert_eq!((c.mode(), c.state_tick), (Some(CommandMode::Damping), 6));
    assert!(c.motors.iter().all(|m| m.kp == 0.0 && m.kd == 3.0));
    let (c, _) = rig.step(&rig.state(7));
    assert!(c.is_valid());
    // E-stop: answered at once, before any further state, and latched.
    while rig.commands.receive().unwrap().is_some() {}
    let mut e = EStop::zeroed();
    e.engaged = 1;
    rig.estop.publish(&e).unwrap();
    let c = rig
        .next_command(Duration::from_secs(5))
        .expect("e-stop command");
    assert_eq!((c.mode(), c.state_tick), (Some(CommandMode::EStop), 7));
    assert!(c.motors.iter().all(|m| m.kp == 0.0 && m.kd == 3.0));
    e.engaged = 0;
    rig.estop.publish(&e).unwrap();
    for k in 8..11 {
        rig.states.publish(&rig.state(k)).unwrap();
        let c = loop {
            let c = rig.next_command(Duration::from_secs(5)).unwrap();
            if c.state_tick == k {
                break c;
            }
        };
        assert_eq!(c.mode(), Some(CommandMode::EStop), "latched at tick {k}");
    }
    let out = rig.stop();
    assert!(out.contains("E-STOP engaged"), "{out}");
    assert!(out.contains("no robot state for"), "{out}");
}

#[test]
fn out_of_limit_targets_are_clamped_to_the_urdf_band_and_rate_limited() {
    // 50× the teacher's action scale: raw targets land far outside the joint limits.
    let m = init_model(
        "act",
        "limits",
        &["--random-output", "--scale-factor", "50"],
    );
    let rig = Rig::start("actlim", &m, ", max_joint_speed = 5.0", "");
    let limits =
        daji_control::kinematics::joint_limits(&std::fs::read_to_string(g1_urdf()).unwrap())
            .unwrap();
    assert_eq!(
        limits[0],
        (-2.5307, 2.8798),
        "left hip pitch, from the URDF"
    );
    // The node's default band: the URDF limits widened by `limit_overshoot`.
    let o = daji_control::act::ActParams::new("m".into()).limit_overshoot;
    assert!(o > 0.0 && o < 0.5, "{o}");
    let limits: [(f32, f32); NUM_JOINTS] =
        std::array::from_fn(|i| (limits[i].0 - o, limits[i].1 + o));
    for i in 0..4 {
        rig.chunks
            .publish(&rig.chunk(i, i * CHUNK_LEN as u64, 2.0 - i as f32))
            .unwrap();
    }
    std::thread::sleep(Duration::from_millis(100));
    let (mut prev, mut at_limit) = (rig.default_q, 0);
    for k in 0..60 {
        let (c, e) = rig.step(&rig.state(k));
        assert_eq!(e.source, 0);
        for i in 0..NUM_JOINTS {
            let q = c.motors[i].q;
            assert!(
                q >= limits[i].0 && q <= limits[i].1,
                "tick {k} joint {i}: {q}"
            );
            assert!(
                (q - prev[i]).abs() <= 5.0 * 0.02 + 1e-5,
                "tick {k} joint {i} rate"
            );
            if q == limits[i].0 || q == limits[i].1 {
                at_limit += 1;
            }
            prev[i] = q;
        }
    }
    assert!(at_limit > 0, "the clamp was exercised");
    rig.stop();
}

#[test]
fn lockstep_60_s_with_a_scripted_intent_stream_every_command_finite_and_in_limits() {
    let m = init_model("act", "lockstep", &["--random-output"]);
    let script = "[[node]]\nname = \"intents\"\nkind = \"intent-script\"\nrespawn = \"never\"\nparams = { seed = 3, scale = 0.5 }\n";
    // Targets strictly inside the URDF limits: no overshoot allowed.
    let rig = Rig::start(
        "actls",
        &m,
        ", wait_for_intent_ms = 5000, limit_overshoot = 0.0",
        script,
    );
    let limits =
        daji_control::kinematics::joint_limits(&std::fs::read_to_string(g1_urdf()).unwrap())
            .unwrap();
    let cfg = daji_sim::SimConfig {
        model: g1_model(),
        mode: daji_sim::SimMode::Lockstep,
        ..Default::default()
    };
    let mut sim = daji_sim::G1Sim::new(&cfg, Path::new(".")).unwrap();
    let mut state = sim.state();
    let ticks = 3000; // 60 s at 50 Hz
    let mut prev: Option<[f32; NUM_JOINTS]> = None;
    let mut chunks_seen = std::collections::BTreeSet::new();
    for _ in 0..ticks {
        let (c, e) = rig.step(&state);
        assert!(c.is_valid(), "tick {}", state.tick);
        assert_eq!(
            e.source, 0,
            "tick {}: the buffer never runs dry",
            state.tick
        );
        assert_eq!(e.robot_time_ns, state.robot_time_ns);
        chunks_seen.insert(e.chunk_index);
        for i in 0..NUM_JOINTS {
            let q = c.motors[i].q;
            assert!(
                q >= limits[i].0 && q <= limits[i].1,
                "tick {} joint {i}",
                state.tick
            );
            if let Some(p) = prev {
                assert!((q - p[i]).abs() <= 0.2 + 1e-5);
            }
        }
        prev = Some(std::array::from_fn(|i| c.motors[i].q));
        sim.tick(Some(&c), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    assert!((sim.sim_time() - 60.0).abs() < 1e-6);
    // Chunks 0..199 executed in order (3000 ticks / 15).
    assert_eq!(chunks_seen.len(), ticks / CHUNK_LEN);
    let out = rig.stop();
    assert!(
        out.contains("UNTRAINED"),
        "logs say the weights are untrained: {out}"
    );
}

#[test]
fn realtime_graph_sim_act_periodic_and_scripted_intents() {
    let m = init_model("act", "rt", &[]);
    let graph = unique_graph("actrt");
    let _clean = CleanGraph(graph.clone());
    let text = format!(
        "{}[[node]]\nname = \"act\"\nkind = \"act\"\ndepends_on = [\"sim\"]\nrespawn = \"never\"\nparams = {{ model = \"{}\", urdf = \"{}\", trigger = \"periodic\" }}\n[[node]]\nname = \"intents\"\nkind = \"intent-script\"\ndepends_on = [\"act\"]\nrespawn = \"never\"\n",
        sim_graph_head(&graph, "realtime"),
        m.display(),
        g1_urdf().display()
    );
    let file = write_graph(&graph, &text);
    let t = Transport::new(&graph, "test-observer").unwrap();
    let executed = t
        .subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)
        .unwrap();
    let mut run = Launched::start(&file, &[]);
    assert!(
        run.wait_for("intents is ready", Duration::from_secs(30))
            .is_some(),
        "{}",
        run.output()
    );
    let start = Instant::now();
    let mut seen: Vec<ExecutedIntent> = Vec::new();
    while start.elapsed() < Duration::from_secs(3) {
        executed.wait(Duration::from_millis(50));
        while let Ok(Some(e)) = executed.receive() {
            seen.push(*e);
        }
    }
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
    // ~50 ticks a second, each answering a newer state, on one robot timeline.
    assert!(seen.len() >= 100, "{} ticks in 3 s", seen.len());
    assert!(seen
        .windows(2)
        .all(|w| w[1].tick > w[0].tick && w[1].robot_time_ns > w[0].robot_time_ns));
    // Once the first chunk is in, the buffer does not run dry.
    let first = seen
        .iter()
        .position(|e| e.source == 0)
        .expect("chunks executed");
    let dry = seen[first..].iter().filter(|e| e.source != 0).count();
    assert_eq!(dry, 0, "ticks without a due latent after the first chunk");
}

#[test]
fn daji_eval_drives_act_with_the_graphs_scripted_intents() {
    let m = init_model("act", "eval", &[]);
    let graph = unique_graph("acteval");
    let text = format!(
        "{}[[node]]\nname = \"act\"\nkind = \"act\"\nparams = {{ model = \"{}\", urdf = \"{}\", trigger = \"state\" }}\n[[node]]\nname = \"intents\"\nkind = \"intent-script\"\nparams = {{ seed = 4 }}\n",
        sim_graph_head(&graph, "lockstep"),
        m.display(),
        g1_urdf().display()
    );
    let file = write_graph(&graph, &text);
    let out = daji()
        .arg("eval")
        .arg(&file)
        .args(["--scenarios", "stand", "--seeds", "1", "--seconds", "2"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("UNTRAINED") && stdout.contains("scripted intents"),
        "{stdout}"
    );
    let row = stdout
        .lines()
        .find(|l| l.starts_with("stand"))
        .expect("a stand row");
    assert!(
        row.split_whitespace().nth(1) == Some("1"),
        "one rollout: {row}"
    );
}
