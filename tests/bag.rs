//! MCAP bags: a 60 s recording of the simulated graph read back by two independent readers
//! (PyPI mcap + mcap-ros2-support, and rosbags), played back and replayed into DAJI-Act bit for
//! bit; `kill -9` of the recorder; bad files; a full disk.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use daji_msgs::RobotState;
use daji_runtime::transport::{topics, Transport};

fn bag_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join("daji-tests")
        .join(format!("bag-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn act_graph(graph: &str, act: &Path, extra: &str) -> String {
    let after = if extra.is_empty() {
        "\"sim\""
    } else {
        "\"rec\""
    };
    format!(
        "{}{extra}[[node]]\nname = \"act\"\nkind = \"act\"\ndepends_on = [{after}]\nrespawn = \"never\"\nparams = {{ model = \"{}\", urdf = \"{}\", trigger = \"periodic\" }}\n[[node]]\nname = \"intents\"\nkind = \"intent-script\"\ndepends_on = [\"act\"]\nrespawn = \"never\"\n",
        sim_graph_head(graph, "realtime"),
        act.display(),
        g1_urdf().display()
    )
}

#[test]
fn a_60_s_recording_is_read_back_by_two_independent_readers_and_replays_bit_for_bit() {
    // Non-zero output layers: the commands depend on the latents, so the replay checks both.
    let act = init_model("act", "bag", &["--random-output"]);
    let graph = unique_graph("bag60");
    let _clean = CleanGraph(graph.clone());
    let dir = bag_dir("60");
    // The recorder starts before Act (act depends on it), so the bag holds Act's whole run.
    let recorder = format!(
        "[[node]]\nname = \"rec\"\nkind = \"recorder\"\ndepends_on = [\"sim\"]\nrespawn = \"never\"\nparams = {{ out = \"{}\", split_s = 20.0, urdf = \"{}\" }}\n",
        dir.display(),
        g1_urdf().display()
    );
    let file = write_graph(&graph, &act_graph(&graph, &act, &recorder));
    let mut run = Launched::start(&file, &["--duration", "62"]);
    assert_eq!(
        run.wait_exit(Duration::from_secs(120)),
        Some(0),
        "{}",
        run.output()
    );
    let out = run.output();
    let closed = out
        .lines()
        .find(|l| l.contains("closed:"))
        .unwrap_or_else(|| panic!("recorder did not close its bag:\n{out}"));
    assert!(closed.contains(", 0 dropped"), "{closed}");

    let r = bag_readers(&["read", dir.to_str().unwrap()]);
    let (m, b) = (&r["mcap"], &r["rosbags"]);
    assert_eq!(m, b, "both readers decode the same messages: {r}");
    let n = |t: &str| m[t].as_u64().unwrap_or(0);
    assert!(n("/daji/iox/robot_state") >= 2800, "≈50 Hz for ≈60 s: {r}");
    // Act starts after the recorder (how long after depends on the machine's load). From its
    // first message on it answers the 50 Hz states: a loaded 2-core machine makes it skip some
    // periods (Act counts them in /diagnostics, shown on failure) and, as Act's clock is not the
    // simulator's, two states can land in one of its periods (it answers the latest).
    for t in [
        "/daji/iox/joint_command",
        "/daji/iox/executed_intent",
        "/joint_states",
        "/tf",
    ] {
        let since = r["states_since_first"][t].as_u64().unwrap_or(u64::MAX);
        println!("{t}: {} of {since} states answered", n(t));
        assert!(n(t) * 100 >= since * 95, "{t}: {r}");
        assert!(n(t) >= 2500, "{t}: {r}");
    }
    assert!(n("/daji/iox/intent_chunk") >= 180, "{r}");
    assert!(n("/daji/iox/diagnostics") >= 100, "{r}");
    assert_eq!(n("/robot_description"), 1);
    assert!(r["robot_description_bytes"].as_u64().unwrap() > 10_000);
    assert_eq!(
        r["seq_gaps"],
        serde_json::json!({}),
        "every published message is in the bag"
    );
    let total: u64 = m
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert!(files.len() >= 3, "split every 20 s: {} files", files.len());
    let meta = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    assert!(meta.contains(&format!("message_count: {total}")), "{meta}");

    // daji bag info agrees.
    let info = daji().args(["bag", "info"]).arg(&dir).output().unwrap();
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let info = String::from_utf8_lossy(&info.stdout);
    assert!(info.contains(&format!("messages: {total}")), "{info}");

    // Replay into DAJI-Act: every command bit for bit.
    let rep = daji()
        .args(["bag", "replay-act"])
        .arg(&dir)
        .arg("--graph")
        .arg(&file)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&rep.stdout);
    assert!(
        rep.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&rep.stderr)
    );
    let compared: u64 = text
        .split_whitespace()
        .nth(1)
        .and_then(|x| x.parse().ok())
        .unwrap();
    assert!(
        compared + 50 >= n("/daji/iox/joint_command") && text.contains(", 0 differ"),
        "{text}"
    );

    // Play the states back onto another graph, 5× faster (250 states/s). The test observes
    // with the recorder's deep queue: with a controller's 4-state queue a loaded CI machine
    // lost 2 of 3045 at 20× and 5 of 3036 at 5×.
    let g2 = unique_graph("play");
    let _c2 = CleanGraph(g2.clone());
    let t = Transport::new(&g2, "test-observer").unwrap();
    let sub = t.observer::<RobotState>(topics::ROBOT_STATE).unwrap();
    let mut play = daji()
        .args(["bag", "play"])
        .arg(&dir)
        .args(["--graph", &g2, "--rate", "5", "--topics", "robot_state"])
        .spawn()
        .unwrap();
    let mut got = 0u64;
    let deadline = Instant::now() + Duration::from_secs(60);
    while got < n("/daji/iox/robot_state") && Instant::now() < deadline {
        sub.wait(Duration::from_millis(50));
        while let Ok(Some(_)) = sub.receive() {
            got += 1;
        }
    }
    assert!(play.wait().unwrap().success());
    assert_eq!(
        got,
        n("/daji/iox/robot_state"),
        "every recorded state played"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn kill_9_leaves_a_bag_readable_up_to_its_last_chunk() {
    let graph = unique_graph("bagk9");
    let _clean = CleanGraph(graph.clone());
    let file = write_graph(
        &graph,
        &format!(
            "{}[[node]]\nname = \"posture\"\nkind = \"posture\"\ndepends_on = [\"sim\"]\n",
            sim_graph_head(&graph, "realtime")
        ),
    );
    let mut run = Launched::start(&file, &[]);
    assert!(run
        .wait_for("posture is ready", Duration::from_secs(30))
        .is_some());
    let dir = bag_dir("k9");
    let mut rec = daji()
        .args(["record", "--graph", &graph, "--out"])
        .arg(&dir)
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(4));
    let killed_ns = daji_msgs::now_ns();
    unsafe { libc::kill(rec.id() as i32, libc::SIGKILL) };
    rec.wait().unwrap();
    run.signal(libc::SIGINT);
    run.wait_exit(Duration::from_secs(20));

    // daji bag info: what is there, and that the file was cut short (exit 1).
    let info = daji().args(["bag", "info"]).arg(&dir).output().unwrap();
    assert_eq!(info.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&info.stdout).contains("TRUNCATED"));
    assert!(String::from_utf8_lossy(&info.stderr).contains("bag recover"));
    // An independent streaming reader gets the same messages.
    let mcap = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap();
    let s = bag_readers(&["stream", mcap.to_str().unwrap()]);
    let streamed = s["messages"].as_u64().unwrap();
    assert!(streamed >= 300, "≥ 3 s of 50 Hz states and commands: {s}");

    // Recovered: complete, readable by rosbags, and at most ~1 s lost before the kill.
    let out = bag_dir("k9rec");
    let r = daji()
        .args(["bag", "recover"])
        .arg(&dir)
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let back = bag_readers(&["read", out.to_str().unwrap()]);
    let total: u64 = back["rosbags"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(total, streamed, "{back}");
    let msgs = daji_recorder::bag::reader::messages(&out).unwrap();
    let last = msgs.iter().map(|m| m.log_ns).max().unwrap();
    assert!(
        killed_ns.saturating_sub(last) <= 1_000_000_000,
        "lost {:.2} s before the kill",
        killed_ns.saturating_sub(last) as f64 / 1e9
    );
    for d in [dir, out] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn bad_bag_files_get_a_clear_error() {
    let dir = bag_dir("bad");
    std::fs::create_dir_all(&dir).unwrap();
    let not = dir.join("notes.mcap");
    std::fs::write(&not, b"this is not an MCAP file at all").unwrap();
    for args in [
        vec!["bag", "info"],
        vec!["bag", "play", "--graph", "nograph"],
    ] {
        let mut c = daji();
        c.args(&args[..2]).arg(&not).args(&args[2..]);
        let o = c.output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(
            e.contains("notes.mcap") && e.contains("not an MCAP file"),
            "{e}"
        );
    }
    let o = daji()
        .args(["bag", "info", "/nonexistent/bag"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/bag"));

    // A complete bag cut in half: what is before the cut is read, and the cut is reported.
    let graph = unique_graph("bagcut");
    let _clean = CleanGraph(graph.clone());
    let file = write_graph(
        &graph,
        &format!(
            "{}[[node]]\nname = \"posture\"\nkind = \"posture\"\ndepends_on = [\"sim\"]\n",
            sim_graph_head(&graph, "realtime")
        ),
    );
    let mut run = Launched::start(&file, &[]);
    assert!(run
        .wait_for("posture is ready", Duration::from_secs(30))
        .is_some());
    let full = dir.join("full");
    let o = daji()
        .args([
            "record",
            "--graph",
            &graph,
            "--duration",
            "3",
            "--flush-s",
            "0.2",
            "--out",
        ])
        .arg(&full)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    run.signal(libc::SIGINT);
    run.wait_exit(Duration::from_secs(20));
    let src = full.join("full_0.mcap");
    let bytes = std::fs::read(&src).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = daji().args(["bag", "info"]).arg(&cut).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("TRUNCATED"), "{text}");
    let n: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("messages: "))
        .and_then(|x| x.trim().parse().ok())
        .unwrap();
    assert!(n > 50, "the first half is readable: {text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_full_disk_stops_the_recording_and_the_graph_runs_on() {
    let graph = unique_graph("bagfull");
    let _clean = CleanGraph(graph.clone());
    let mnt = bag_dir("fullmnt");
    std::fs::create_dir_all(&mnt).unwrap();
    let file = write_graph(
        &graph,
        &format!(
            "{}[[node]]\nname = \"posture\"\nkind = \"posture\"\ndepends_on = [\"sim\"]\n[[node]]\nname = \"rec\"\nkind = \"recorder\"\ndepends_on = [\"sim\"]\nrespawn = \"never\"\nparams = {{ out = \"{}/bag\", compression = \"none\", flush_s = 0.1, urdf = \"\" }}\n",
            sim_graph_head(&graph, "realtime"),
            mnt.display()
        ),
    );
    // A 200 KB disk in a private mount namespace: full after about a second. 10 s: the duration
    // counts from launch, and a loaded machine once took 4 s to load the simulator.
    let mut cmd = Command::new("unshare");
    cmd.args(["-m", "sh", "-c"])
        .arg(format!(
            "mount -t tmpfs -o size=200k tmpfs '{}' && exec \"$0\" launch \"$1\" --duration 10",
            mnt.display()
        ))
        .arg(env!("CARGO_BIN_EXE_daji"))
        .arg(&file);
    let mut run = Launched::spawn(cmd);
    assert_eq!(
        run.wait_exit(Duration::from_secs(60)),
        Some(0),
        "{}",
        run.output()
    );
    let out = run.output();
    assert!(
        out.contains("recording stopped") && out.contains("No space left"),
        "{out}"
    );
    assert!(out.contains("ended early"), "{out}");
    let ticks: u64 = out
        .lines()
        .find_map(|l| l.split("stopped at tick ").nth(1))
        .and_then(|x| x.split_whitespace().next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{out}"));
    assert!(
        out.contains("duration reached") && ticks >= 150,
        "the graph ran to the end: {ticks} ticks\n{out}"
    );
    assert!(!out.contains("panicked"), "{out}");
    let _ = std::fs::remove_dir_all(&mnt);
}

/// One run, one bag: a recorder killed mid-run is respawned by the supervisor and continues
/// the same bag in its next file, the cut file rewritten complete; both independent readers
/// decode every file, and `daji bag info` finds nothing truncated.
#[test]
fn a_respawned_recorder_continues_the_same_bag() {
    let graph = unique_graph("bagresp");
    let _clean = CleanGraph(graph.clone());
    let dir = bag_dir("resp");
    let file = write_graph(
        &graph,
        &format!(
            "{}[[node]]\nname = \"posture\"\nkind = \"posture\"\ndepends_on = [\"sim\"]\n\
             [[node]]\nname = \"rec\"\nkind = \"recorder\"\ndepends_on = [\"sim\"]\nrespawn = \"on-failure\"\n\
             respawn_delay_s = 0.2\nparams = {{ out = \"{}\", urdf = \"\" }}\n",
            sim_graph_head(&graph, "realtime"),
            dir.display()
        ),
    );
    let mut run = Launched::start(&file, &[]);
    assert!(
        run.wait_for("rec is ready", Duration::from_secs(30))
            .is_some(),
        "{}",
        run.output()
    );
    std::thread::sleep(Duration::from_secs(3));
    let (pid, _) = children(run.child.id())
        .into_iter()
        .find(|(_, cmd)| cmd.contains("--name rec"))
        .expect("the recorder process");
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    assert!(
        run.wait_for("rec is ready again", Duration::from_secs(20))
            .is_some(),
        "{}",
        run.output()
    );
    std::thread::sleep(Duration::from_secs(3));
    run.signal(libc::SIGINT);
    assert_eq!(run.wait_exit(Duration::from_secs(20)), Some(0));
    let out = run.output();
    assert!(out.contains("continuing bag"), "{out}");

    let info = daji().args(["bag", "info"]).arg(&dir).output().unwrap();
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    let files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
        .collect();
    assert_eq!(
        files.len(),
        2,
        "the killed recorder's file and the respawned one's"
    );
    let back = bag_readers(&["read", dir.to_str().unwrap()]);
    let states = |r: &str| back[r]["/daji/iox/robot_state"].as_u64().unwrap_or(0);
    assert_eq!(states("mcap"), states("rosbags"), "{back}");
    assert!(
        states("rosbags") >= 250,
        "≥ 5 of the 6 s of 50 Hz states in one bag: {back}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
