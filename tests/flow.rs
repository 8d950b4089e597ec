//! DAJI-Flow as a real process: with the MuJoCo sim and DAJI-Act in lockstep for 60 s of robot
//! time with two instruction switches, and alone against bad instructions. Weights are seeded
//! and UNTRAINED (`daji flow init`, `daji act init`); the text encoder is the real MiniLM.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::*;
use daji_msgs::{ExecutedIntent, Instruction, IntentChunk, Message, CHUNK_LEN};
use daji_runtime::transport::{topics, Transport};

const DT: u64 = 20_000_000;

fn flow_node(model: &Path) -> String {
    format!(
        "[[node]]\nname = \"flow\"\nkind = \"flow\"\nrespawn = \"never\"\nenv = {{ RAYON_NUM_THREADS = \"1\" }}\nparams = {{ model = \"{}\", default_instruction = \"stand still\", seed = 2 }}\n",
        model.display()
    )
}

fn say(t: &daji_runtime::transport::Publisher<Instruction>, id: u64, text: &str) {
    t.publish(&Instruction::new(id, text, 0, 0).unwrap())
        .unwrap();
}

#[test]
fn lockstep_60_s_sim_act_flow_with_two_instruction_switches() {
    let act = init_model("act", "flow", &[]);
    let flow = init_model("flow", "ls", &["--random-output"]);
    let graph = unique_graph("flowls");
    let _clean = CleanGraph(graph.clone());
    let urdf = g1_urdf();
    let text = format!(
        "{}[[node]]\nname = \"act\"\nkind = \"act\"\ndepends_on = [\"sim\"]\nrespawn = \"never\"\nparams = {{ model = \"{}\", urdf = \"{}\", trigger = \"state\", wait_for_intent_ms = 10000 }}\n{}",
        sim_graph_head(&graph, "lockstep"),
        act.display(),
        urdf.display(),
        flow_node(&flow)
    );
    let file = write_graph(&graph, &text);
    let t = Transport::new(&graph, "test-observer").unwrap();
    let executed = t
        .subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)
        .unwrap();
    let instructions = t.publisher::<Instruction>(topics::INSTRUCTION).unwrap();
    let mut run = Launched::start(&file, &[]);
    let deadline = Instant::now() + Duration::from_secs(400);
    let mut seen: Vec<ExecutedIntent> = Vec::new();
    let mut switched = [false, false];
    while seen.last().is_none_or(|e| e.robot_time_ns < 60_000_000_000) {
        assert!(
            Instant::now() < deadline,
            "60 s of robot time not reached:\n{}",
            run.output()
        );
        executed.wait(Duration::from_millis(20));
        while let Ok(Some(e)) = executed.receive() {
            if e.source != 3 {
                seen.push(*e);
            }
        }
        let t_now = seen.last().map_or(0, |e| e.robot_time_ns);
        for (k, (at, id, text)) in [(20u64, 1u64, "walk forward"), (40, 2, "turn left")]
            .iter()
            .enumerate()
        {
            if !switched[k] && t_now >= at * 1_000_000_000 {
                say(&instructions, *id, text);
                switched[k] = true;
            }
        }
    }
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
    let out = run.output();

    // Every tick executed a latent from a chunk (the buffer never ran dry), tick after tick.
    assert!(seen.len() >= 3000, "{} ticks", seen.len());
    if let Some(i) = seen.iter().position(|e| e.source != 0) {
        let around: Vec<_> = seen[i.saturating_sub(20)..(i + 3).min(seen.len())]
            .iter()
            .map(|e| (e.tick, e.chunk_index, e.frame, e.instruction_id, e.source))
            .collect();
        panic!(
            "tick {} (t = {} ns) had no due latent (source {}); (tick, chunk, frame, instruction, source) before it: {around:?}\n{out}",
            seen[i].tick, seen[i].robot_time_ns, seen[i].source
        );
    }
    for w in seen.windows(2) {
        assert_eq!(
            w[1].robot_time_ns,
            w[0].robot_time_ns + DT,
            "one report per tick"
        );
        // Contiguous chunks: the next frame of the same chunk, or frame 0 of a newer one (at
        // its end, or where an immediate switch handed over), never a frame twice or skipped.
        let same = w[1].chunk_index == w[0].chunk_index && w[1].frame == w[0].frame + 1;
        let next = w[1].chunk_index > w[0].chunk_index && w[1].frame == 0;
        assert!(
            same || next,
            "at {} ns: chunk {} frame {} after chunk {} frame {}",
            w[1].robot_time_ns,
            w[1].chunk_index,
            w[1].frame,
            w[0].chunk_index,
            w[0].frame
        );
        if next && w[0].frame + 1 < CHUNK_LEN as u32 {
            assert_ne!(
                w[1].instruction_id, w[0].instruction_id,
                "a mid-chunk hand-over"
            );
        }
    }
    // The instructions took effect within two chunks of being sent, and in order.
    let first_with = |id: u64| {
        seen.iter()
            .find(|e| e.instruction_id == id)
            .map(|e| e.robot_time_ns)
    };
    let t1 = first_with(1).expect("instruction 1 executed");
    let t2 = first_with(2).expect("instruction 2 executed");
    // (1 s: the test reacts to the robot clock with some lag; Flow hands over at the earliest
    // frame it can reach, in lockstep at the latest where the published chunks end.)
    assert!(
        (20_000_000_000..=21_000_000_000).contains(&t1),
        "switch 1 at {t1}"
    );
    assert!(
        (40_000_000_000..=41_000_000_000).contains(&t2),
        "switch 2 at {t2}"
    );
    assert!(seen
        .iter()
        .filter(|e| e.robot_time_ns < 20_000_000_000)
        .all(|e| e.instruction_id == 0));
    assert!(seen
        .iter()
        .filter(|e| e.robot_time_ns > t2)
        .all(|e| e.instruction_id == 2));
    assert!(
        out.contains("UNTRAINED")
            && out.contains("switched (immediate): first chunk with the new instruction"),
        "{out}"
    );
}

/// A Flow node alone in a graph, with the test playing DAJI-Act: its graph guard, the ports
/// (executed intents and instructions out, chunks in) and the running graph, once Flow is up.
struct LoneFlow {
    _clean: CleanGraph,
    _t: Transport,
    executed: daji_runtime::transport::Publisher<ExecutedIntent>,
    instructions: daji_runtime::transport::Publisher<Instruction>,
    chunks: daji_runtime::transport::Subscriber<IntentChunk>,
    run: Launched,
}

fn lone_flow(tag: &str) -> LoneFlow {
    let flow = init_model("flow", tag, &[]);
    let graph = unique_graph(&format!("flow{tag}"));
    let clean = CleanGraph(graph.clone());
    let file = write_graph(
        &graph,
        &format!(
            "[graph]\nname = \"{graph}\"\nexternal = [\"executed_intent\"]\n{}",
            flow_node(&flow)
        ),
    );
    let t = Transport::new(&graph, "test-act").unwrap();
    let executed = t
        .publisher::<ExecutedIntent>(topics::EXECUTED_INTENT)
        .unwrap();
    let instructions = t.publisher::<Instruction>(topics::INSTRUCTION).unwrap();
    let chunks = t.subscriber::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    let mut run = Launched::start(&file, &[]);
    assert!(
        run.wait_for("text encoder", Duration::from_secs(60))
            .is_some(),
        "{}",
        run.output()
    );
    std::thread::sleep(Duration::from_millis(300));
    LoneFlow {
        _clean: clean,
        _t: t,
        executed,
        instructions,
        chunks,
        run,
    }
}

#[test]
fn bad_instructions_are_rejected_and_generation_goes_on() {
    let LoneFlow {
        _clean,
        _t,
        executed,
        instructions,
        chunks,
        mut run,
    } = lone_flow("bad");
    // Play Act's clock: standing ticks (source 2) at 50 Hz of robot time, fast.
    let mut tick = 0u64;
    let mut got: Vec<IntentChunk> = Vec::new();
    let mut advance = |n: u64, got: &mut Vec<IntentChunk>| {
        for _ in 0..n {
            let mut e = ExecutedIntent::zeroed();
            e.tick = tick;
            e.robot_time_ns = tick * DT;
            e.source = 2;
            executed.publish(&e).unwrap();
            tick += 1;
            std::thread::sleep(Duration::from_millis(10));
            while let Ok(Some(c)) = chunks.receive() {
                got.push(*c);
            }
        }
    };
    advance(40, &mut got);
    // Bad messages as a foreign writer could put them on the topic.
    let mut bad = Instruction::zeroed();
    bad.id = 10; // empty
    instructions.publish(&bad).unwrap();
    bad.id = 11; // invalid UTF-8
    bad.text[..4].copy_from_slice(&[0xff, 0xfe, b'a', b'b']);
    bad.len = 4;
    instructions.publish(&bad).unwrap();
    bad.id = 12; // control character
    bad.text[..5].copy_from_slice(b"wa\x07lk");
    bad.len = 5;
    instructions.publish(&bad).unwrap();
    bad.id = 13; // longer than the message can hold (a 1 MB text cannot be sent at all)
    bad.len = 1 << 20;
    instructions.publish(&bad).unwrap();
    advance(60, &mut got);
    let before = got.len();
    assert!(
        before >= 4,
        "chunks keep coming: {before}\n{}",
        run.output()
    );
    assert!(
        got.iter().all(|c| c.instruction_id == 0),
        "still the default instruction"
    );
    say(&instructions, 20, "walk forward");
    advance(60, &mut got);
    assert!(
        got[before..].iter().any(|c| c.instruction_id == 20),
        "a good one is taken"
    );
    assert!(got.iter().all(|c| c.is_finite()));
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
    let out = run.output();
    for (id, why) in [
        (10, "empty"),
        (11, "not valid UTF-8"),
        (12, "control character"),
        (13, "maximum"),
    ] {
        assert!(
            out.lines()
                .any(|l| l.contains(&format!("instruction {id} rejected")) && l.contains(why)),
            "instruction {id} ({why}) logged:\n{out}"
        );
    }
}

#[test]
fn daji_say_refuses_bad_text_with_the_reason() {
    use std::io::Write;
    let graph = unique_graph("say");
    let _clean = CleanGraph(graph.clone());
    let run = |input: &[u8]| {
        let mut c = daji()
            .args(["say", "-", "--graph", &graph, "--repeat-for", "0"])
            .stdin(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        c.stdin.take().unwrap().write_all(input).unwrap();
        let out = c.wait_with_output().unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run("walk ".repeat(200_000).as_bytes()); // 1 MB
    assert_eq!(code, Some(2));
    assert!(
        err.contains("999999 bytes") && err.contains("maximum is 1024"),
        "{err}"
    );
    let (code, err) = run(b"\xff\xfe walk");
    assert_eq!(code, Some(2));
    assert!(err.contains("not valid UTF-8"), "{err}");
    let (code, err) = run(b"   \n ");
    assert_eq!(code, Some(2));
    assert!(err.contains("empty"), "{err}");
    let (code, err) = run(b"walk\x1b[2J forward");
    assert_eq!(code, Some(2));
    assert!(err.contains("control character"), "{err}");
    // A valid instruction to a graph that is not running: refused, and nothing is left in
    // shared memory.
    let (code, err) = run(b"walk forward");
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("is not running"), "{err}");
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(&format!("daji_{graph}_")))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}

/// 2000 valid instructions in about 2.4 s (a buggy UI, a script in a loop) while the robot
/// clock runs in real time: Flow coalesces them (the newest wins, the rest are counted), a
/// chunk always covers the robot's next tick, and the last instruction is the one generated.
#[test]
fn an_instruction_flood_coalesces_and_chunks_stay_ahead_of_the_robot() {
    let LoneFlow {
        _clean,
        _t,
        executed,
        instructions,
        chunks,
        mut run,
    } = lone_flow("flood");
    let texts = [
        "walk forward",
        "turn left",
        "wave your right hand",
        "stand still",
    ];
    let (mut tick, mut next_id) = (0u64, 100u64);
    let mut covered_until = 0u64; // robot time up to which received chunks hold latents
    let mut got: Vec<IntentChunk> = Vec::new();
    let mut uncovered = Vec::new();
    // Act's clock in real time: 50 ticks of standing, 120 ticks of flood (17 a tick), 60 after.
    for phase_ticks in [50u64, 120, 60] {
        for _ in 0..phase_ticks {
            let start = Instant::now();
            if phase_ticks == 120 {
                for _ in 0..17 {
                    say(&instructions, next_id, texts[(next_id % 4) as usize]);
                    next_id += 1;
                }
            }
            while let Ok(Some(c)) = chunks.receive() {
                covered_until = covered_until.max(c.first_frame_ns + CHUNK_LEN as u64 * DT);
                got.push(*c);
            }
            if tick > 25 && covered_until <= tick * DT {
                uncovered.push(tick);
            }
            let mut e = ExecutedIntent::zeroed();
            e.tick = tick;
            e.robot_time_ns = tick * DT;
            e.source = 2;
            executed.publish(&e).unwrap();
            tick += 1;
            std::thread::sleep(Duration::from_millis(20).saturating_sub(start.elapsed()));
        }
    }
    let last = next_id - 1;
    assert_eq!(next_id - 100, 2040);
    assert!(
        uncovered.is_empty(),
        "ticks with no chunk covering them: {uncovered:?}\n{}",
        run.output()
    );
    assert!(
        got.iter().rev().take(3).all(|c| c.instruction_id == last),
        "the last instruction ({last}) is the one generated: {:?}",
        got.iter()
            .rev()
            .take(3)
            .map(|c| c.instruction_id)
            .collect::<Vec<_>>()
    );
    run.signal(libc::SIGINT);
    assert_eq!(run.wait_exit(Duration::from_secs(20)), Some(0));
    let out = run.output();
    assert!(
        out.contains("instructions superseded by newer ones"),
        "the dropped instructions are counted:\n{out}"
    );
    let encoded = out.lines().filter(|l| l.contains("(encoded in")).count();
    assert!(
        encoded < 1000,
        "coalesced: {encoded} encodes for 2040 instructions"
    );
}
