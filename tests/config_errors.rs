//! Bad graph files: one clear error line naming file, key and expectation; exit code 2;
//! nothing started.

mod common;

use common::*;

const GOOD: &str = r#"
[graph]
name = "GRAPH"
[[node]]
name = "talker"
kind = "demo-talker"
params = { rate_hz = 50.0 }
[[node]]
name = "listener"
kind = "demo-listener"
depends_on = ["talker"]
"#;

/// Runs `daji launch` on `text`; asserts exit 2, one stderr line, no node started, no shared
/// memory created. Returns the error line.
fn launch_fails(tag: &str, text: Option<&str>) -> String {
    let graph = unique_graph(tag);
    let path = match text {
        Some(t) => write_graph(&graph, &t.replace("GRAPH", &graph)),
        None => std::env::temp_dir()
            .join("daji-tests")
            .join(format!("{graph}-missing.toml")),
    };
    let out = daji().arg("launch").arg(&path).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(out.status.code(), Some(2), "stderr: {stderr}");
    assert_eq!(
        stderr.lines().count(),
        1,
        "exactly one error line, got:\n{stderr}"
    );
    assert!(
        stdout.is_empty() && !stderr.contains("starting"),
        "nothing may start: {stdout}{stderr}"
    );
    assert!(
        shm_files(&graph).is_empty(),
        "no shared memory may be created"
    );
    let line = stderr.trim_end().to_string();
    assert!(
        line.starts_with(&format!("daji: error: {}", path.display())),
        "names the file: {line}"
    );
    line
}

#[test]
fn good_graph_passes_check() {
    let graph = unique_graph("ok");
    let path = write_graph(&graph, &GOOD.replace("GRAPH", &graph));
    let out = daji().arg("check").arg(&path).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("start order: talker → listener"));
}

#[test]
fn missing_file() {
    let e = launch_fails("miss", None);
    assert!(e.contains("cannot read the graph file"), "{e}");
    assert!(e.contains("No such file"), "{e}");
}

#[test]
fn unknown_key() {
    let e = launch_fails(
        "unk",
        Some(&GOOD.replace(
            "depends_on = [\"talker\"]",
            "depends_on = [\"talker\"]\nrespwan = \"always\"",
        )),
    );
    assert!(
        e.contains(":12:1: key `node[1].respwan`"),
        "line and key: {e}"
    );
    assert!(
        e.contains("unknown field `respwan`, expected one of"),
        "{e}"
    );
}

#[test]
fn unknown_param_of_a_node_kind() {
    let e = launch_fails("unkp", Some(&GOOD.replace("rate_hz = 50.0", "rate = 50.0")));
    assert!(e.contains("key `node[0].params.rate`"), "{e}");
    assert!(
        e.contains("unknown field `rate`, expected one of `rate_hz`"),
        "{e}"
    );
}

#[test]
fn wrong_type() {
    let e = launch_fails(
        "type",
        Some(&GOOD.replace("rate_hz = 50.0", "rate_hz = \"fast\"")),
    );
    assert!(e.contains("key `node[0].params.rate_hz`"), "{e}");
    assert!(
        e.contains("invalid type: string \"fast\", expected f64"),
        "{e}"
    );
    let e = launch_fails(
        "type2",
        Some(&GOOD.replace(
            "kind = \"demo-listener\"",
            "kind = \"demo-listener\"\nrespawn = 3",
        )),
    );
    assert!(e.contains("key `node[1].respawn`"), "{e}");
}

#[test]
fn out_of_range_value() {
    let e = launch_fails(
        "range",
        Some(&GOOD.replace("rate_hz = 50.0", "rate_hz = -5.0")),
    );
    assert!(
        e.contains("key `node[0].params.rate_hz`: expected a rate in (0, 10000] Hz, found -5"),
        "{e}"
    );
}

#[test]
fn dependency_cycle() {
    let e = launch_fails(
        "cyc",
        Some(&GOOD.replace(
            "kind = \"demo-talker\"",
            "kind = \"demo-talker\"\ndepends_on = [\"listener\"]",
        )),
    );
    assert!(
        e.contains("dependency cycle: talker → listener → talker"),
        "{e}"
    );
}

#[test]
fn missing_dependency_and_unknown_kind() {
    let e = launch_fails(
        "dep",
        Some(&GOOD.replace("depends_on = [\"talker\"]", "depends_on = [\"talkr\"]")),
    );
    assert!(e.contains("key `node[1].depends_on[0]`: node \"listener\" depends on \"talkr\", which is not a node"), "{e}");
    let e = launch_fails("kind", Some(&GOOD.replace("demo-listener", "demo-lisener")));
    assert!(
        e.contains(
            "key `node[1].kind`: unknown node kind \"demo-lisener\"; expected one of: demo-talker"
        ),
        "{e}"
    );
}

#[test]
fn invalid_toml_syntax() {
    let e = launch_fails(
        "syn",
        Some(&GOOD.replace("name = \"talker\"", "name = \"talker")),
    );
    assert!(e.contains(":5:"), "has a line number: {e}");
}

#[test]
fn bad_duration_flag() {
    let graph = unique_graph("durf");
    let path = write_graph(&graph, &GOOD.replace("GRAPH", &graph));
    let out = daji()
        .arg("launch")
        .arg(&path)
        .args(["--duration", "-1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn act_node_with_a_missing_or_broken_model() {
    let act = |params: &str| {
        format!("[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"act\"\nkind = \"act\"\nparams = {{ {params} }}\n")
    };
    let e = launch_fails("actm", Some(&act("model = \"/nonexistent/daji-act\"")));
    assert!(
        e.contains("node[0].params.model") && e.contains("cannot read the DAJI-Act manifest"),
        "{e}"
    );
    // A manifest whose weights file is not safetensors.
    let dir = std::env::temp_dir()
        .join("daji-tests")
        .join(format!("badmodel-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let seeded = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(".deps/models/daji-act-seeded-untrained/manifest.toml");
    std::fs::copy(&seeded, dir.join("manifest.toml")).unwrap();
    std::fs::write(dir.join("weights.safetensors"), b"garbage").unwrap();
    let e = launch_fails(
        "actw",
        Some(&act(&format!("model = \"{}\"", dir.display()))),
    );
    assert!(
        e.contains("weights.safetensors") && e.contains("not a valid safetensors file"),
        "{e}"
    );
    // Out-of-range parameters are named, with the value found.
    for (graph, param, found) in [
        ("actp", "max_joint_speed = -1.0", "-1"),
        ("acto", "limit_overshoot = 0.8", "0.8"),
    ] {
        let e = launch_fails(
            graph,
            Some(&act(&format!("model = \"{}\", {param}", seeded.display()))),
        );
        let key = param.split(' ').next().unwrap();
        assert!(
            e.contains(&format!("node[0].params.{key}")) && e.contains(found),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn flow_node_with_a_bad_guidance() {
    let flow = |model: &std::path::Path, guidance: &str| {
        format!(
            "[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"flow\"\nkind = \"flow\"\nparams = {{ model = \"{}\", guidance = {guidance} }}\n",
            model.display()
        )
    };
    let shipped = repo().join("models/daji-flow-g1");
    let e = launch_fails("flowg", Some(&flow(&shipped, "-1.0")));
    assert!(
        e.contains("node[0].params.guidance") && e.contains("finite number ≥ 0, found -1"),
        "{e}"
    );
    // A model trained without text dropout has no null text to guide from.
    let seeded = init_model("flow", "guid", &["--text", "hashed"]);
    let e = launch_fails("flowg2", Some(&flow(&seeded, "2.0")));
    assert!(
        e.contains("node[0].params.guidance") && e.contains("trained with text dropout"),
        "{e}"
    );
    // Nor a pooled-text branch to carry the instruction alone.
    let file = format!(
        "[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"flow\"\nkind = \"flow\"\nparams = {{ model = \"{}\", sentence_only = true }}\n",
        seeded.display()
    );
    let e = launch_fails("flows", Some(&file));
    assert!(
        e.contains("node[0].params.sentence_only")
            && e.contains("lacks the pooled-text branch (text_pool) and a null text"),
        "{e}"
    );
    // A switch rule that does not exist.
    let file = format!(
        "[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"flow\"\nkind = \"flow\"\nparams = {{ model = \"{}\", switch = \"later\" }}\n",
        shipped.display()
    );
    let e = launch_fails("flowsw", Some(&file));
    assert!(
        e.contains("node[0].params.switch")
            && e.contains("unknown variant `later`, expected `immediate` or `boundary`"),
        "{e}"
    );
}

#[test]
fn ros2_bridge_with_bad_params() {
    let node = |params: &str| {
        format!("[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"ros2\"\nkind = \"ros2\"\nparams = {{ {params} }}\n")
    };
    let e = launch_fails("rosif", Some(&node("interface = \"nosuchif0\"")));
    assert!(
        e.contains("key `node[0].params.interface`: no network interface \"nosuchif0\""),
        "{e}"
    );
    let e = launch_fails("rosdom", Some(&node("domain_id = 300")));
    assert!(
        e.contains("node[0].params.domain_id") && e.contains("300"),
        "{e}"
    );
    let e = launch_fails("rosint", Some(&node("intent = \"both\"")));
    assert!(
        e.contains("key `node[0].params.intent`: unknown variant `both`, expected one of `off`, `send`, `receive`"),
        "{e}"
    );
    let e = launch_fails("roshw", Some(&node("hardware = { ramp_s = -1.0 }")));
    assert!(e.contains("node[0].params.hardware.ramp_s"), "{e}");
    let e = launch_fails(
        "roshw2",
        Some(&node("topics = { lowstate = \"\" }, hardware = {}")),
    );
    assert!(e.contains("hardware mode needs topics.lowstate"), "{e}");
    let e = launch_fails("rosurdf", Some(&node("urdf = \"no/such.urdf\"")));
    assert!(
        e.contains("node[0].params.urdf") && e.contains("no/such.urdf: file not found"),
        "{e}"
    );
}

/// Every graph the project ships passes `daji check` (kinds, params, model files, cycles).
#[test]
fn every_shipped_config_passes_check() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "toml") {
            let out = daji().arg("check").arg(&p).output().unwrap();
            assert!(
                out.status.success(),
                "{}: {}",
                p.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            n += 1;
        }
    }
    assert!(n >= 10, "found {n} graphs");
}

#[test]
fn recorder_with_bad_params() {
    let node = |params: &str| {
        format!("[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"rec\"\nkind = \"recorder\"\nparams = {{ {params} }}\n")
    };
    let e = launch_fails("rect", Some(&node("topics = [\"robot_stat\"]")));
    assert!(
        e.contains("key `node[0].params.topics[0]`: unknown topic \"robot_stat\"; expected one of: robot_state"),
        "{e}"
    );
    let e = launch_fails("recr", Some(&node("ros_topics = [\"/mystery\"]")));
    assert!(
        e.contains("node[0].params.ros_topics[0]") && e.contains("/mystery:pkg/msg/Type"),
        "{e}"
    );
    // /tf is derived from the states unless tf = false; recording it from ROS 2 too is refused.
    let e = launch_fails("rectf", Some(&node("ros_topics = [\"/tf\"]")));
    assert!(
        e.contains("node[0].params.ros_topics[0]") && e.contains("set tf = false"),
        "{e}"
    );
    let e = launch_fails("recc", Some(&node("compression = \"gzip\"")));
    assert!(
        e.contains("node[0].params.compression") && e.contains("`zstd`"),
        "{e}"
    );
    let e = launch_fails("recf", Some(&node("flush_s = 0.0")));
    assert!(e.contains("node[0].params.flush_s"), "{e}");
    let e = launch_fails("recu", Some(&node("urdf = \"no/such/robot.urdf\"")));
    assert!(
        e.contains("node[0].params.urdf") && e.contains("robot.urdf: file not found"),
        "{e}"
    );
}

#[test]
fn reference_intents_with_bad_params() {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = repo.join("models/daji-act-g1");
    let walker = repo.join("configs/policies/holosoma_g1_walk.toml");
    let node = |params: &str| {
        format!("[graph]\nname = \"GRAPH\"\n[[node]]\nname = \"intents\"\nkind = \"intent-script\"\nparams = {{ pattern = \"reference\", {params} }}\n")
    };
    let ok = format!(
        "model = \"{}\", walker = \"{}\"",
        model.display(),
        walker.display()
    );
    let e = launch_fails(
        "refb",
        Some(&node(&format!(
            "{ok}, behaviours = [\"stand\", \"moonwalk\"]"
        ))),
    );
    assert!(
        e.contains("node[0].params.behaviours[1]") && e.contains("unknown behaviour \"moonwalk\""),
        "{e}"
    );
    let e = launch_fails("refe", Some(&node(&format!("{ok}, behaviours = []"))));
    assert!(e.contains("node[0].params.behaviours"), "{e}");
    let e = launch_fails(
        "refm",
        Some(&node(&format!(
            "walker = \"{}\", behaviours = [\"stand\"]",
            walker.display()
        ))),
    );
    assert!(
        e.contains("node[0].params.model") && e.contains("distilled DAJI-Act model"),
        "{e}"
    );
    // The seeded model has the paper's 778-D o_ref, not this teacher's: not distilled here.
    let seeded = repo.join(".deps/models/daji-act-seeded-untrained");
    let e = launch_fails(
        "refs",
        Some(&node(&format!(
            "model = \"{}\", walker = \"{}\", behaviours = [\"stand\"]",
            seeded.display(),
            walker.display()
        ))),
    );
    assert!(e.contains("arch.d_ref is 778"), "{e}");
}

#[test]
fn check_prints_how_the_nodes_connect() {
    let graph = unique_graph("edges");
    let path = write_graph(&graph, &GOOD.replace("GRAPH", &graph));
    let out = daji().arg("check").arg(&path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("talker.chunks → listener.chunks (intent_chunk)"),
        "{text}"
    );
}

#[test]
fn an_input_no_node_writes_is_refused() {
    // The listener reads a topic the talker does not write.
    let text = GOOD.replace(
        "depends_on = [\"talker\"]",
        "depends_on = [\"talker\"]\ninputs = { chunks = \"chunks_b\" }",
    );
    let e = launch_fails("noprod", Some(&text));
    assert!(e.contains("key `node[1].inputs.chunks`"), "{e}");
    assert!(
        e.contains("no node of the graph writes topic \"chunks_b\""),
        "{e}"
    );
}

#[test]
fn two_writers_of_one_topic_are_refused() {
    let text = format!(
        "{GOOD}[[node]]\nname = \"talker2\"\nkind = \"demo-talker\"\nparams = {{ rate_hz = 10.0 }}\n"
    );
    let e = launch_fails("twowriters", Some(&text));
    assert!(e.contains("key `node[2].outputs.chunks`"), "{e}");
    assert!(
        e.contains("node \"talker\" also writes topic \"intent_chunk\""),
        "{e}"
    );
}

#[test]
fn a_rename_of_a_port_the_kind_lacks_is_refused() {
    let text = GOOD.replace(
        "params = { rate_hz = 50.0 }",
        "params = { rate_hz = 50.0 }\noutputs = { chunkz = \"x\" }",
    );
    let e = launch_fails("noport", Some(&text));
    assert!(e.contains("key `node[0].outputs.chunkz`"), "{e}");
    assert!(
        e.contains("kind \"demo-talker\" has no output port \"chunkz\"; its outputs: chunks"),
        "{e}"
    );
}
