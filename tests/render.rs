//! `daji render`: a PNG of the robot and a GIF of a run, checked to show something.

mod common;

use common::*;

fn graph_file() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/g1_sim.toml")
}

#[test]
fn render_writes_a_png_of_the_robot() {
    let out = std::env::temp_dir().join(format!("daji-render-cli-{}.png", std::process::id()));
    let r = daji()
        .arg("render")
        .arg(graph_file())
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        bytes.len() > 20_000,
        "a real picture, not an empty one: {} bytes",
        bytes.len()
    );
}

#[test]
fn render_writes_a_gif_of_a_run_whose_frames_are_not_blank() {
    let out = std::env::temp_dir().join(format!("daji-render-cli-{}.gif", std::process::id()));
    let r = daji()
        .arg("render")
        .arg(graph_file())
        .args([
            "--seconds",
            "0.5",
            "--fps",
            "10",
            "--width",
            "160",
            "--height",
            "120",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(stdout.contains("6 frames"), "{stdout}");
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(&out).unwrap()).unwrap();
    let mut frames = 0;
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height), (160, 120));
        let distinct: std::collections::HashSet<&[u8]> = f.buffer.chunks(4).collect();
        assert!(
            distinct.len() > 20,
            "frame {frames} has {} colours",
            distinct.len()
        );
        frames += 1;
    }
    assert_eq!(frames, 6);
}

#[test]
fn render_bag_draws_a_recorded_run() {
    use std::time::Duration;
    let graph = unique_graph("rbag");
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
    let bag = tmp("render-bag");
    let _ = std::fs::remove_dir_all(&bag);
    let o = daji()
        .args([
            "record",
            "--graph",
            &graph,
            "--duration",
            "2",
            "--topics",
            "robot_state",
            "--out",
        ])
        .arg(&bag)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    run.signal(libc::SIGINT);
    run.wait_exit(Duration::from_secs(20));

    let out = bag.join("run.gif");
    let r = daji()
        .args(["render", "--bag"])
        .arg(&bag)
        .args([
            "--fps",
            "10",
            "--seconds",
            "1",
            "--width",
            "160",
            "--height",
            "120",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // 1 s at 10 frames per second of robot time, both ends included.
    assert!(stdout.contains("11 frames of"), "{stdout}");
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::fs::File::open(&out).unwrap()).unwrap();
    let mut frames = 0;
    while let Some(f) = dec.read_next_frame().unwrap() {
        let distinct: std::collections::HashSet<&[u8]> = f.buffer.chunks(4).collect();
        assert!(
            distinct.len() > 20,
            "frame {frames}: {} colours",
            distinct.len()
        );
        frames += 1;
    }
    assert_eq!(frames, 11);
    // Nothing to draw: a clear error.
    let r = daji()
        .args(["render", "--bag"])
        .arg(&bag)
        .args(["--from", "999", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!r.status.success());
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("no robot state after --from 999 s"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    let _ = std::fs::remove_dir_all(&bag);
}
