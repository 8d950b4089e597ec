//! The live view against an independent Foxglove WebSocket client (PyPI websockets, written from
//! the protocol's specification, decoding protobuf from the advertised schemas): the main graph
//! serves the robot model (URDF and meshes over the socket), transforms, joints, base, the
//! instruction, intents, Act timing and node health at the graph's rates, refuses files outside
//! the robot model, and a client that stops reading holds nobody up. Inside a private loopback
//! network namespace (the main graph starts DDS).

mod common;

use std::process::{Child, Stdio};
use std::time::Duration;

use common::netns::Netns;
use common::*;

fn client(ns: &Netns, args: &[&str]) -> Child {
    let root = env!("CARGO_MANIFEST_DIR");
    ns.cmd("python3")
        .arg(format!("{root}/tests/liveview/client.py"))
        .args(args)
        .env("PYTHONPATH", format!("{root}/.deps/liveclient/wheel"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn finish(c: Child) -> serde_json::Value {
    let out = c.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "client: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The topics `docs/foxglove/daji_layout.json` names: plot paths, raw-message and log panels,
/// the 3D panel's URDF layer.
fn layout_topics() -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("docs/foxglove/daji_layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut topics = Vec::new();
    for (id, cfg) in layout["configById"].as_object().unwrap() {
        let topic_of = |path: &str| path.split(['.', '{']).next().unwrap().to_string();
        if id.starts_with("Plot!") {
            for p in cfg["paths"].as_array().unwrap() {
                topics.push(topic_of(p["value"].as_str().unwrap()));
            }
        } else if id.starts_with("RawMessages!") {
            topics.push(topic_of(cfg["topicPath"].as_str().unwrap()));
        } else if id.starts_with("RosOut!") {
            topics.push(cfg["topicToRender"].as_str().unwrap().to_string());
        } else if id.starts_with("3D!") {
            for l in cfg["layers"].as_object().unwrap().values() {
                if l["layerId"] == "foxglove.Urdf" {
                    topics.push(l["topic"].as_str().unwrap().to_string());
                }
            }
        }
    }
    topics.sort();
    topics.dedup();
    assert!(topics.len() >= 8, "{topics:?}");
    topics
}

#[test]
fn a_foxglove_client_sees_the_robot_live_and_a_stalled_one_holds_nobody_up() {
    let graph = unique_graph("view");
    let _clean = CleanGraph(graph.clone());
    let bag = tmp("view-bag");
    let file = main_graph_copy(&graph, &bag);
    let ns = Netns::loopback("v");
    let mut cmd = ns.daji();
    cmd.arg("launch").arg(&file);
    let mut run = Launched::spawn(cmd);
    let up = run.wait_for("view is ready", Duration::from_secs(120));
    assert!(up.is_some(), "graph did not start:\n{}", run.output());
    assert!(
        run.output()
            .contains("live view on ws://127.0.0.1:8765 (this machine only)"),
        "{}",
        run.output()
    );
    std::thread::sleep(Duration::from_secs(2));
    let url = "ws://127.0.0.1:8765";

    // A client reading everything for 5 s; an instruction arrives meanwhile.
    let watch = client(&ns, &["watch", url, "5"]);
    std::thread::sleep(Duration::from_millis(1500));
    let said = ns
        .daji()
        .args(["say", "walk forward", "--graph", &graph])
        .output()
        .unwrap();
    let said_out = String::from_utf8_lossy(&said.stdout);
    assert!(
        said.status.success(),
        "{said_out}{}",
        String::from_utf8_lossy(&said.stderr)
    );
    assert!(
        said_out.contains("understood as walk_forward"),
        "{said_out}"
    );
    assert!(said_out.contains("in effect from robot time"), "{said_out}");
    let seen = finish(watch);
    println!("{seen}");
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    assert!(seen["capabilities"]
        .as_array()
        .unwrap()
        .iter()
        .any(|c| c == "assets"));
    assert_eq!(seen["decode_errors"], 0, "{seen}");
    let count = |t: &str| seen["count"][t].as_u64().unwrap_or(0);
    let first = &seen["first"];
    let rate = |t: &str| seen["rate_hz"][t].as_f64().unwrap_or(0.0);
    for t in [
        "/tf",
        "/joint_states",
        "/daji/joint_command",
        "/daji/base",
        "/daji/intent",
    ] {
        assert!(
            (45.0..55.0).contains(&rate(t)),
            "{t} at the 50 Hz state rate: {seen}"
        );
        assert!(count(t) >= 150, "{t}: {seen}");
    }
    assert!((0.5..1.5).contains(&rate("/daji/nodes")), "{seen}");
    assert!(
        count("/daji/act_timing") >= 4,
        "both Acts, once a second: {seen}"
    );
    assert_eq!(
        count("/robot_description"),
        1,
        "sent when the client subscribed: {seen}"
    );
    // `daji say` repeats its instruction until Flow has it (one id).
    assert!(count("/daji/instruction") >= 1, "{seen}");
    assert!(count("/log") >= 1, "the instruction in the log: {seen}");
    assert!(
        count("/daji/instruction_status") >= 2,
        "accepted, then in effect: {seen}"
    );
    assert_eq!(
        first["/daji/instruction_status"]["status"], "accepted",
        "{seen}"
    );
    assert_eq!(
        first["/tf"]["transforms"], 40,
        "world → pelvis and 39 URDF joints: {seen}"
    );
    assert_eq!(first["/joint_states"]["joints"], 29);
    assert_eq!(first["/daji/intent"]["latent"].as_array().unwrap().len(), 4);
    assert_eq!(first["/daji/instruction"]["text"], "walk forward");
    let nodes = first["/daji/nodes"]["nodes"].as_array().unwrap();
    for n in ["sim", "act", "act_standby", "flow", "ros2", "rec", "view"] {
        assert!(
            nodes.iter().any(|v| v["name"] == n),
            "{n} in /daji/nodes: {nodes:?}"
        );
    }
    // Every topic the shipped Foxglove layout shows is one the live view advertises.
    for t in layout_topics() {
        assert!(
            seen["channels"].get(&t).is_some(),
            "layout topic {t} is advertised: {seen}"
        );
    }
    // The robot model's meshes come over the socket; nothing outside its folder does.
    assert!(seen["meshes"].as_u64().unwrap() >= 30, "{seen}");
    assert_eq!(seen["mesh_fetch"]["status"], 0, "{seen}");
    assert!(
        seen["mesh_fetch"]["bytes"].as_u64().unwrap() > 10_000,
        "{seen}"
    );
    assert_eq!(seen["mesh_fetch"]["head"], "solid", "an STL file: {seen}");
    assert_eq!(seen["outside_fetch"]["status"], 1, "{seen}");

    // Something the robot cannot do is refused: exit 3, the reason, the robot carries on.
    let said = ns
        .daji()
        .args(["say", "qwxz plorf vrenk", "--graph", &graph])
        .output()
        .unwrap();
    let said_out = String::from_utf8_lossy(&said.stdout);
    assert_eq!(said.status.code(), Some(3), "{said_out}");
    assert!(said_out.contains("NOT understood"), "{said_out}");
    assert!(
        said_out.contains("still doing \"walk forward\""),
        "{said_out}"
    );

    // One client stops reading (its socket fills); another, meanwhile, still gets every state.
    let stalled = client(&ns, &["stall", url, "7"]);
    std::thread::sleep(Duration::from_secs(2));
    let other = finish(client(&ns, &["watch", url, "4"]));
    let stall = finish(stalled);
    let r = other["rate_hz"]["/tf"].as_f64().unwrap_or(0.0);
    assert!(
        (45.0..55.0).contains(&r),
        "a second client at full rate while one stalls: {other}"
    );
    assert!(
        stall["read_after"].as_u64().unwrap() > 0,
        "the stalled client reads again: {stall}"
    );
    let out = run.output();
    assert!(!out.contains("panicked"), "{out}");

    run.signal(libc::SIGINT);
    let code = run.wait_exit(Duration::from_secs(30));
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_dir_all(&bag);
    assert_eq!(code, Some(0), "{}", run.output());
}
