//! The main graph (`configs/g1_daji.toml`: realtime MuJoCo G1, a hot-standby pair of DAJI-Act,
//! DAJI-Flow, the ROS 2 bridge) under faults while the robot walks, through `daji bench faults`:
//! real processes killed with SIGKILL, a real instruction flood over DDS (as root in a private
//! loopback-only network namespace). Checks what must hold, not how fast.

mod common;

use common::*;

#[test]
fn the_robot_stays_up_when_act_or_flow_dies_or_instructions_flood() {
    let dir = tmp("faults");
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("faults.json");
    let out = daji()
        .current_dir(repo())
        .args([
            "bench", "faults", "--trials", "2", "--flood", "2000", "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "bench faults failed:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let faults = v.as_array().unwrap();
    let fault = |name: &str| {
        faults
            .iter()
            .find(|f| f["fault"].as_str().unwrap().contains(name))
            .unwrap_or_else(|| panic!("no {name} in {v}"))
    };
    for name in ["active act", "instructions on ROS 2", "SIGKILL flow"] {
        let f = fault(name);
        assert_eq!(f["robot_up"], f["trials"], "{name}: the robot fell\n{text}");
        assert_eq!(f["ok"], true, "{name}: {}\n{text}", f["note"]);
    }
    // The standby answers every state the dead Act would have: at most one is late, by less
    // than a period.
    let act = fault("active act");
    assert_eq!(act["unanswered_states"], 0, "{text}");
    assert!(
        act["longest_command_gap_ms"].as_f64().unwrap() < 40.0,
        "{text}"
    );
    assert!(act["back_to_healthy_s"].as_f64().unwrap() <= 2.0, "{text}");
    // Without a standby (both killed) the graph still recovers.
    assert_eq!(fault("both acts")["ok"], true, "{text}");
    // Nothing of the bench's graph is left in shared memory.
    let graph = text
        .split("launched as graph ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .expect("the bench names its graph");
    assert!(
        shm_files(graph).is_empty(),
        "left in /dev/shm: {:?}",
        shm_files(graph)
    );
}
