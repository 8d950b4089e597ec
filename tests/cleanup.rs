//! Stale iceoryx2 resources of a SIGKILLed node process are found and removed.

mod common;

use std::io::{BufRead, BufReader};
use std::time::Duration;

use common::*;
use daji_runtime::transport;

#[test]
fn resources_of_a_killed_node_are_cleaned_at_startup() {
    let graph = unique_graph("dead");
    let file = write_graph(
        &graph,
        &format!(
            "[graph]\nname = \"{graph}\"\n[[node]]\nname = \"talker\"\nkind = \"demo-talker\"\n"
        ),
    );
    // A node started by hand, outside any supervisor, then killed without a chance to clean.
    let mut node = daji()
        .args(["node", "demo-talker", "--graph"])
        .arg(&file)
        .args(["--name", "talker"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The node logs "ready" once its topics are open.
    let mut stderr = BufReader::new(node.stderr.take().unwrap());
    let mut line = String::new();
    while !line.contains("ready") {
        line.clear();
        assert!(
            stderr.read_line(&mut line).unwrap() > 0,
            "the node ended before it was ready"
        );
    }
    unsafe { libc::kill(node.id() as i32, libc::SIGKILL) };
    node.wait().unwrap();
    let left = shm_files(&graph);
    assert!(
        left.iter().any(|f| f.ends_with(".data")),
        "the killed node left its data segment behind: {left:?}"
    );

    // `daji launch` cleans them before it starts anything.
    let mut run = Launched::start(&file, &["--duration", "0.5"]);
    assert_eq!(run.wait_exit(Duration::from_secs(20)), Some(0));
    let out = run.output();
    assert!(
        out.contains("removed stale iceoryx2 resources of 1 dead node(s)"),
        "{out}"
    );
    assert!(shm_files(&graph).is_empty(), "{:?}", shm_files(&graph));
    // Nothing is left to clean.
    assert_eq!(transport::remove_graph_files(&graph).unwrap(), 0);
}
