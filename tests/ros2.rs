//! The ROS 2 bridge against real DDS, every test inside private network namespaces:
//! - an independent DDS stack (Eclipse Cyclone DDS for Python, its own IDL types) publishes
//!   instructions that DAJI-Flow receives, decodes `/joint_states`, `/lowcmd` (re-computing the
//!   CRC), `/daji/joint_command` and `/diagnostics`, sends malformed instructions that are
//!   dropped with a log line, and engages the e-stop;
//! - Flow and Act on two "hosts" (namespaces joined by veth) exchange intent chunks over ROS 2;
//!   cutting the link makes Act fall back to its safe behaviour, restoring it resumes the stream;
//! - hardware mode against a stand-in G1 motor board (Cyclone DDS): LowState in (bad CRCs
//!   dropped), start-up ramp, then the policy, `mode_machine` echoed, damping on exit.

mod common;

use std::time::{Duration, Instant};

use common::netns::Netns;
use common::*;
use daji_msgs::{CommandMode, ExecutedIntent, IntentChunk, JointCommand};
use daji_runtime::transport::{topics, Transport};

fn act_node(model: &std::path::Path, depends: &str) -> String {
    format!(
        "[[node]]\nname = \"act\"\nkind = \"act\"\ndepends_on = [{depends}]\nrespawn = \"never\"\nparams = {{ model = \"{}\", urdf = \"{}\", trigger = \"periodic\" }}\n",
        model.display(),
        g1_urdf().display()
    )
}

fn flow_node(model: &std::path::Path, depends: &str) -> String {
    format!(
        "[[node]]\nname = \"flow\"\nkind = \"flow\"\ndepends_on = [{depends}]\nrespawn = \"never\"\nstartup_timeout_s = 60.0\nenv = {{ RAYON_NUM_THREADS = \"1\" }}\nparams = {{ model = \"{}\", default_instruction = \"stand still\" }}\n",
        model.display()
    )
}

fn bridge_node(params: &str) -> String {
    format!("[[node]]\nname = \"ros2\"\nkind = \"ros2\"\nrespawn = \"never\"\nparams = {{ {params} }}\n")
}

/// Runs the peer to completion; its JSON line.
fn peer(ns: &Netns, args: &[&str]) -> serde_json::Value {
    let out = ns.peer(args).output().unwrap();
    assert!(
        out.status.success(),
        "peer {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("peer {args:?} printed {text:?}: {e}"))
}

#[test]
fn an_independent_cyclone_dds_peer_drives_and_reads_the_graph() {
    let act = init_model("act", "ros2", &[]);
    let flow = init_model("flow", "ros2", &[]);
    let graph = unique_graph("ros2p");
    let _clean = CleanGraph(graph.clone());
    // A recorder that also records two ROS 2 topics: one from the Cyclone peer, one from the
    // bridge.
    let bag = std::env::temp_dir()
        .join("daji-tests")
        .join(format!("bag-ros2-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&bag);
    let text = format!(
        "{}{}{}{}[[node]]\nname = \"rec\"\nkind = \"recorder\"\nrespawn = \"never\"\nparams = {{ out = \"{}\", urdf = \"\", ros_topics = [\"/daji/instruction\", \"/daji/joint_command\"] }}\n",
        sim_graph_head(&graph, "realtime"),
        act_node(&act, "\"sim\""),
        flow_node(&flow, "\"act\""),
        bridge_node(""),
        bag.display()
    );
    let file = write_graph(&graph, &text);
    let ns = Netns::loopback("p");
    let mut cmd = ns.daji();
    cmd.arg("launch").arg(&file);
    let mut run = Launched::spawn(cmd);
    assert!(
        run.wait_for("ros2 is ready", Duration::from_secs(90))
            .is_some(),
        "graph did not start:\n{}",
        run.output()
    );

    // Outbound: the peer decodes every topic with its own IDL and recomputes the LowCmd CRC.
    let seen = peer(&ns, &["listen", "4"]);
    let n = |k: &str| seen[k].as_u64().unwrap();
    assert!(n("joint_states") >= 100, "~50 Hz for 4 s: {seen}");
    assert!(n("joint_command") >= 100, "{seen}");
    assert!(n("lowcmd") >= 100, "{seen}");
    assert_eq!(n("lowcmd_crc_ok"), n("lowcmd"), "every CRC matches: {seen}");
    assert_eq!(n("lowcmd_finite"), n("lowcmd"), "{seen}");
    assert!(n("diagnostics") >= 2, "{seen}");
    assert_eq!(seen["names"][3], "left_knee_joint");
    assert_eq!(seen["names"].as_array().unwrap().len(), 29);
    let diag: Vec<&str> = seen["diag_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    for node in ["sim", "act", "flow", "ros2"] {
        assert!(
            diag.iter().any(|d| d.ends_with(node)),
            "{node} in /diagnostics: {diag:?}"
        );
    }
    let modes = seen["lowcmd_sample"]["modes"].as_array().unwrap();
    assert!(modes[..29].iter().all(|m| m == 1) && modes[29..].iter().all(|m| m == 0));
    // The robot model, as robot_state_publisher gives it: the peer joined after the bridge sent
    // /robot_description and /tf_static once (transient local), and still gets both; /tf at
    // the state rate, every joint of the URDF posed.
    assert!(n("imu") >= 100, "{seen}");
    assert!(n("tf") >= 100, "{seen}");
    assert!(
        n("tf") + 5 >= n("joint_states"),
        "/tf at the state rate, as /joint_states: {seen}"
    );
    assert_eq!(n("tf_finite"), n("tf"), "{seen}");
    assert_eq!(
        n("robot_description"),
        1,
        "late joiner gets the URDF: {seen}"
    );
    let meshes = n("robot_description_meshes");
    assert!(meshes >= 30, "{seen}");
    assert_eq!(
        n("robot_description_mesh_files"),
        meshes,
        "every mesh a file:// URI that exists: {seen}"
    );
    assert_eq!(n("tf_static"), 1, "{seen}");
    let frames = |k: &str| -> Vec<String> {
        seen[k]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    let moving = frames("tf_frames");
    assert_eq!(
        moving.len(),
        1 + 29,
        "world → pelvis and 29 joints: {moving:?}"
    );
    assert!(moving.contains(&"world>pelvis".to_string()), "{moving:?}");
    assert!(
        moving.contains(&"left_hip_pitch_link>left_hip_roll_link".to_string()),
        "{moving:?}"
    );
    let fixed = frames("tf_static_frames");
    assert!(
        !fixed.is_empty() && fixed.iter().all(|f| !moving.contains(f)),
        "{fixed:?}"
    );

    // Inbound: a std_msgs/String from Cyclone reaches DAJI-Flow.
    peer(&ns, &["say", "walk in a circle", "--repeat", "2"]);
    assert!(
        run.wait_for("\"walk in a circle\" (encoded", Duration::from_secs(20))
            .is_some(),
        "Flow did not get the instruction:\n{}",
        run.output()
    );

    // Malformed input: invalid UTF-8, 1 MB, a control character, a wrong type on the topic.
    peer(&ns, &["bad-type", "1"]);
    peer(&ns, &["bad", "1"]);
    std::thread::sleep(Duration::from_millis(500));
    let out = run.output();
    let drops: Vec<&str> = out
        .lines()
        .filter(|l| l.contains("/daji/instruction: dropped message"))
        .collect();
    assert!(
        drops
            .iter()
            .any(|l| l.contains("does not decode") && !l.contains("UTF-8")),
        "wrong type dropped: {drops:#?}"
    );
    assert!(
        drops
            .iter()
            .any(|l| l.contains("does not decode") && l.contains("UTF-8")),
        "invalid UTF-8 dropped: {drops:#?}"
    );
    assert!(
        drops.iter().any(|l| l.contains("1048576 bytes")),
        "1 MB string refused: {drops:#?}"
    );
    assert!(
        drops.iter().any(|l| l.contains("control character")),
        "{drops:#?}"
    );
    assert!(
        drops.iter().any(|l| l.contains("not NUL-terminated")),
        "a string without its NUL is refused: {drops:#?}"
    );
    assert!(
        drops.iter().any(|l| l.contains("NUL before its end")),
        "a string with a NUL inside is refused: {drops:#?}"
    );
    assert!(
        !out.contains("\"walk forwar\"") && !out.contains("\"walk\""),
        "a malformed string is never repaired into an instruction:\n{out}"
    );
    assert!(!out.contains("panicked"), "{out}");
    // Still alive and still taking good instructions.
    peer(&ns, &["say", "wave your right hand", "--repeat", "2"]);
    assert!(
        run.wait_for("\"wave your right hand\" (encoded", Duration::from_secs(20))
            .is_some(),
        "Flow stopped taking instructions after the bad ones:\n{}",
        run.output()
    );

    // daji's own CLI over ROS 2 (no ROS 2 installation): say and echo.
    let out = ns
        .daji()
        .args(["say", "--ros", "turn left"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Flow's answer came back over ROS 2 (/daji/instruction_status); this seeded Flow has no
    // understanding check, so it takes the text as it is.
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(said.contains("understood as an instruction"), "{said}");
    assert!(said.contains("in effect from robot time"), "{said}");
    assert!(
        run.wait_for("\"turn left\" (encoded", Duration::from_secs(20))
            .is_some(),
        "{}",
        run.output()
    );
    let out = ns
        .daji()
        .args(["say", "--ros", "bad\u{7}"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "refused before sending");
    let out = ns
        .daji()
        .args([
            "echo",
            "--ros",
            "/lowcmd",
            "--count",
            "3",
            "--timeout",
            "10",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    assert_eq!(lines[0]["motor_cmd"].as_array().unwrap().len(), 35);

    // E-stop over ROS 2: Act latches, /lowcmd turns to damping (kp 0).
    peer(&ns, &["estop"]);
    let after = peer(&ns, &["listen", "1.5"]);
    assert!(after["lowcmd"].as_u64().unwrap() > 10, "{after}");
    assert_eq!(
        after["lowcmd_sample"]["kp3"], 0.0,
        "damping after e-stop: {after}"
    );
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
}

#[test]
fn the_main_graphs_bag_holds_what_the_bridge_put_on_the_wire() {
    let graph = unique_graph("wire");
    let _clean = CleanGraph(graph.clone());
    let bag = tmp("wire-bag");
    let _ = std::fs::remove_dir_all(&bag);
    let file = main_graph_copy(&graph, &bag);
    let ns = Netns::loopback("w");
    let mut cmd = ns.daji();
    cmd.arg("launch").arg(&file);
    let mut run = Launched::spawn(cmd);
    let started = run.wait_for("rec is ready", Duration::from_secs(120));
    assert!(started.is_some(), "graph did not start:\n{}", run.output());
    std::thread::sleep(Duration::from_secs(2));
    let seen = peer(&ns, &["listen", "5", "--keys"]);
    std::thread::sleep(Duration::from_secs(1));
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(30)),
        Some(0),
        "{}",
        run.output()
    );

    let r = bag_readers(&["keys", bag.to_str().unwrap()]);
    assert_eq!(
        r["mcap"], r["rosbags"],
        "both readers decode the same messages"
    );
    for topic in [
        "/joint_states",
        "/imu",
        "/tf",
        "/daji/joint_command",
        "/lowcmd",
        "/diagnostics",
    ] {
        let got: Vec<u64> = serde_json::from_value(seen["keys"][topic].clone()).unwrap();
        let bagged: Vec<u64> = serde_json::from_value(r["mcap"][topic].clone()).unwrap();
        assert!(
            got.len() >= if topic == "/diagnostics" { 3 } else { 200 },
            "{topic}: peer got {}",
            got.len()
        );
        // While both listened, the bag holds exactly what the peer received, in order.
        let at = bagged.iter().position(|k| *k == got[0]);
        let window = at.map(|i| &bagged[i..(i + got.len()).min(bagged.len())]);
        println!(
            "{topic}: peer {} messages, bag {} (whole run)",
            got.len(),
            bagged.len()
        );
        assert_eq!(
            window,
            Some(&got[..]),
            "{topic}: the bag's messages over the peer's window"
        );
        assert!(
            bagged.len() > got.len(),
            "{topic}: the bag covers the whole run"
        );
    }
    assert_eq!(
        r["robot_description_meshes"].as_array().unwrap().len(),
        1,
        "{r}"
    );
    assert!(
        r["robot_description_meshes"][0].as_u64().unwrap() >= 30,
        "{r}"
    );
    assert_eq!(r["tf_static_frames"].as_array().unwrap().len(), 1, "{r}");
    // `daji bag info` lists the wire topics.
    let info = run_ok(&["bag", "info", bag.to_str().unwrap()]);
    for topic in [
        "/lowcmd",
        "/imu",
        "/tf_static",
        "/robot_description",
        "/daji/joint_command",
    ] {
        assert!(info.contains(topic), "{topic} in bag info:\n{info}");
    }
}

#[test]
fn intent_chunks_cross_a_link_and_act_falls_back_when_it_is_cut() {
    let act = init_model("act", "veth", &[]);
    let flow = init_model("flow", "veth", &[]);
    let (ga, gb) = (unique_graph("hosta"), unique_graph("hostb"));
    let _ca = CleanGraph(ga.clone());
    let _cb = CleanGraph(gb.clone());
    let a = Netns::bare("a");
    let b = Netns::bare("b");
    let (va, _vb) = Netns::link(&a, &b);
    // Host A: Flow only. Host B: the robot (sim) and Act. Only ROS 2 joins them.
    let file_a = write_graph(
        &ga,
        &format!(
            "[graph]\nname = \"{ga}\"\n{}{}",
            bridge_node("interface = \"10.201.0.1\", intent = \"send\""),
            flow_node(&flow, "\"ros2\"")
        ),
    );
    let file_b = write_graph(
        &gb,
        &format!(
            "{}{}{}",
            sim_graph_head(&gb, "realtime"),
            act_node(&act, "\"sim\""),
            bridge_node("interface = \"10.201.0.2\", intent = \"receive\"")
        ),
    );
    let t = Transport::new(&gb, "test-observer").unwrap();
    let executed = t
        .subscriber::<ExecutedIntent>(topics::EXECUTED_INTENT)
        .unwrap();
    let chunks = t.subscriber::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    let commands = t.subscriber::<JointCommand>(topics::JOINT_COMMAND).unwrap();
    let mut cmd_b = b.daji();
    cmd_b.arg("launch").arg(&file_b);
    let mut run_b = Launched::spawn(cmd_b);
    assert!(
        run_b
            .wait_for("ros2 is ready", Duration::from_secs(60))
            .is_some(),
        "{}",
        run_b.output()
    );
    let mut cmd_a = a.daji();
    cmd_a.arg("launch").arg(&file_a);
    let mut run_a = Launched::spawn(cmd_a);
    assert!(
        run_a
            .wait_for("flow is ready", Duration::from_secs(90))
            .is_some(),
        "{}",
        run_a.output()
    );

    // Watches host B for `secs`: (executed intents, chunks, commands).
    let watch = |secs: f64| {
        let end = Instant::now() + Duration::from_secs_f64(secs);
        let (mut e, mut c, mut j) = (Vec::new(), Vec::new(), Vec::new());
        while Instant::now() < end {
            executed.wait(Duration::from_millis(20));
            while let Ok(Some(x)) = executed.receive() {
                e.push(*x);
            }
            while let Ok(Some(x)) = chunks.receive() {
                c.push(*x);
            }
            while let Ok(Some(x)) = commands.receive() {
                j.push(*x);
            }
        }
        (e, c, j)
    };
    let all_safe = |j: &[JointCommand]| {
        j.iter()
            .all(|c| c.is_valid() && c.mode() == Some(CommandMode::Normal))
    };

    // Linked: chunks generated on A drive Act on B.
    let deadline = Instant::now() + Duration::from_secs(60);
    let (e, c, j) = loop {
        let (e, c, j) = watch(3.0);
        if e.iter().filter(|x| x.source == 0).count() >= 100 || Instant::now() > deadline {
            break (e, c, j);
        }
    };
    let from_chunks = e.iter().filter(|x| x.source == 0).count();
    assert!(
        from_chunks >= 100 && c.len() >= 5,
        "Act ran on chunks from host A: {from_chunks} ticks, {} chunks\nA:\n{}\nB:\n{}",
        c.len(),
        run_a.output(),
        run_b.output()
    );
    assert!(
        c.windows(2)
            .all(|w| w[1].chunk_index > w[0].chunk_index
                || w[1].first_frame_ns >= w[0].first_frame_ns)
    );
    assert!(all_safe(&j));

    // Cut: no chunk arrives, Act holds the last latent, then stands (source 2), commands safe.
    // What it already has lasts up to 0.7 s: the current chunk (0.3 s), the one Flow sent
    // ahead of it (`lead_chunks` = 1, 0.3 s) and the 0.1 s hold.
    a.set_link(&va, false);
    let _ = watch(0.8);
    let (e, _, j) = watch(2.0);
    assert!(
        !e.is_empty() && !j.is_empty(),
        "Act keeps running without the link"
    );
    assert!(
        e.iter().all(|x| x.source == 2),
        "no intent after the cut: {:?}",
        e.iter().map(|x| x.source).collect::<Vec<_>>()
    );
    assert!(all_safe(&j), "commands stay finite, in limits, Normal");
    assert!(run_b.output().contains("act"), "host B still running");

    // Restored: the stream resumes.
    a.set_link(&va, true);
    let deadline = Instant::now() + Duration::from_secs(40);
    loop {
        let (e, _, _) = watch(2.0);
        if e.iter().filter(|x| x.source == 0).count() > 20 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "chunks did not resume after the link came back\nA:\n{}\nB:\n{}",
            run_a.output(),
            run_b.output()
        );
    }
    run_a.signal(libc::SIGINT);
    run_b.signal(libc::SIGINT);
    assert_eq!(
        run_a.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run_a.output()
    );
    assert_eq!(
        run_b.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run_b.output()
    );
}

#[test]
fn hardware_mode_ramps_then_runs_the_policy_against_a_lowstate_board() {
    let act = init_model("act", "hw", &[]);
    let graph = unique_graph("hw");
    let _clean = CleanGraph(graph.clone());
    let text = format!(
        "[graph]\nname = \"{graph}\"\nexternal = [\"intent_chunk\"]\n{}{}",
        bridge_node("hardware = { ramp_s = 1.0, settle_s = 0.5 }"),
        act_node(&act, "\"ros2\"")
    );
    let file = write_graph(&graph, &text);
    let ns = Netns::loopback("h");
    let board = ns
        .peer(&["robot", "9"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut cmd = ns.daji();
    cmd.arg("launch").arg(&file);
    let mut run = Launched::spawn(cmd);
    assert!(
        run.wait_for("act is ready", Duration::from_secs(30))
            .is_some(),
        "{}",
        run.output()
    );
    assert!(
        run.wait_for("the policy takes over", Duration::from_secs(10))
            .is_some(),
        "{}",
        run.output()
    );
    std::thread::sleep(Duration::from_secs(2));
    run.signal(libc::SIGINT);
    assert_eq!(
        run.wait_exit(Duration::from_secs(20)),
        Some(0),
        "{}",
        run.output()
    );
    let out = board.wait_with_output().unwrap();
    let r: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    let log = run.output();
    assert!(r["lowcmd"].as_u64().unwrap() > 50, "{r}");
    assert_eq!(
        r["lowcmd_crc_ok"], r["lowcmd"],
        "every LowCmd CRC is right: {r}"
    );
    assert_eq!(
        r["mode_machine"],
        serde_json::json!([5]),
        "echoed from LowState: {r}"
    );
    assert!(
        r["q3_first"].as_f64().unwrap().abs() < 0.05,
        "the ramp starts at the measured pose: {r}"
    );
    assert!(r["kp_first"].as_f64().unwrap() > 0.0, "{r}");
    // Knee kp: the start-up posture's, then the policy's (its model's gains), then damping.
    let kp: Vec<f64> = r["kp3_values"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(kp[0], daji_msgs::g1::G1_STIFF_KP[3], "{r}");
    assert!(
        kp.iter().any(|&k| k > 0.0 && k != kp[0]),
        "the policy's commands reached the board: {r}"
    );
    assert_eq!(r["kp_last"], 0.0, "damping on exit: {r}");
    assert!(r["kd_last"].as_f64().unwrap() > 0.0, "{r}");
    assert!(r["bad_crc_sent"].as_u64().unwrap() > 0);
    assert!(
        log.contains("/lowstate: dropped message") && log.contains("CRC mismatch"),
        "{log}"
    );
    assert!(
        log.contains("sending") && log.contains("damping commands"),
        "{log}"
    );
}
