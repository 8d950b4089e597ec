//! Publishers and subscribers built from different message layouts refuse to connect, with an
//! error that names both layouts — between two real processes over real iceoryx2.
//!
//! The "other build" is this test process, which defines `IntentChunk` the way a changed daji
//! version might; the real `daji echo` binary is the peer.

mod common;

use std::process::Stdio;
use std::time::{Duration, Instant};

use common::*;
use daji_msgs::{Header, IntentChunk, Message, ZeroCopySend};
use daji_runtime::transport::{topics, Transport, TransportError};

/// `Message` for a test chunk type: type name, format kind and version as given, queueing as
/// the real `IntentChunk`.
macro_rules! chunk_message {
    ($t:ty, $name:literal, $kind:literal, $ver:literal) => {
        unsafe impl Message for $t {
            const TYPE_NAME: &'static str = $name;
            const FORMAT: u32 = daji_msgs::format($kind, $ver);
            const QUEUE_DEPTH: usize = IntentChunk::QUEUE_DEPTH;
            const HISTORY: usize = IntentChunk::HISTORY;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
        }
    };
}

/// A layout change without a version bump: one more latent row.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("daji/IntentChunk/v1")]
struct ChangedChunk {
    header: Header,
    chunk_index: u64,
    first_frame_ns: u64,
    instruction_id: u64,
    latents: [[f32; 64]; 16],
}
chunk_message!(ChangedChunk, "daji/IntentChunk/v1", 3, 1);

/// A version bump with the same size.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("daji/IntentChunk/v2")]
struct NextVersionChunk {
    header: Header,
    chunk_index: u64,
    first_frame_ns: u64,
    instruction_id: u64,
    latents: [[f32; 64]; 15],
}
chunk_message!(NextVersionChunk, "daji/IntentChunk/v2", 3, 2);

fn echo_stderr(graph: &str) -> (Option<i32>, String) {
    let out = daji()
        .args([
            "echo",
            topics::INTENT_CHUNK,
            "--graph",
            graph,
            "--timeout",
            "1",
        ])
        .stdout(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn subscriber_refuses_a_publisher_of_a_changed_layout() {
    let graph = unique_graph("lay");
    let _clean = CleanGraph(graph.clone());
    let t = Transport::new(&graph, "other-build").unwrap();
    let _p = t.publisher::<ChangedChunk>(topics::INTENT_CHUNK).unwrap();
    let (code, err) = echo_stderr(&graph);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("topic 'intent_chunk': message layouts differ, refusing to connect"),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "'daji/IntentChunk/v1' ({} bytes",
            std::mem::size_of::<IntentChunk>()
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "daji/IntentChunk/v1 ({} bytes",
            std::mem::size_of::<ChangedChunk>()
        )),
        "names the peer's layout: {err}"
    );
}

#[test]
fn subscriber_refuses_a_publisher_of_another_version() {
    let graph = unique_graph("ver");
    let _clean = CleanGraph(graph.clone());
    let t = Transport::new(&graph, "other-build").unwrap();
    let _p = t
        .publisher::<NextVersionChunk>(topics::INTENT_CHUNK)
        .unwrap();
    assert_eq!(
        std::mem::size_of::<NextVersionChunk>(),
        std::mem::size_of::<IntentChunk>()
    );
    let (code, err) = echo_stderr(&graph);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("message layouts differ"), "{err}");
    assert!(
        err.contains("the graph already has 'daji/IntentChunk/v2"),
        "{err}"
    );
}

#[test]
fn publisher_refuses_a_subscriber_of_another_layout() {
    let graph = unique_graph("rev");
    let _clean = CleanGraph(graph.clone());
    // The real daji process creates the topic with this build's layout...
    let echo = spawn_echo(topics::INTENT_CHUNK, &graph, 1, 20);
    let t = Transport::new(&graph, "other-build").unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !t.topic_exists(topics::INTENT_CHUNK).unwrap() {
        assert!(
            Instant::now() < deadline,
            "daji echo never opened the topic"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // ...then the other build cannot publish on it.
    let err = match t.publisher::<NextVersionChunk>(topics::INTENT_CHUNK) {
        Err(e @ TransportError::IncompatibleLayout { .. }) => e,
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("a publisher of another layout connected"),
    };
    let msg = err.to_string();
    assert!(
        msg.contains("'daji/IntentChunk/v2'") && msg.contains("daji/IntentChunk/v1 ("),
        "{msg}"
    );
    // A compatible publisher connects and is received.
    let p = t.publisher::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    p.publish_with(|c| c.chunk_index = 5).unwrap();
    let out = echo.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("chunk 5"));
}

/// Same type name and size but a wrong `Header::format`: what a buggy bridge or a foreign
/// writer could put into shared memory. Caught per message.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("daji/IntentChunk/v1")]
struct MislabelledChunk {
    header: Header,
    chunk_index: u64,
    first_frame_ns: u64,
    instruction_id: u64,
    latents: [[f32; 64]; 15],
}
chunk_message!(MislabelledChunk, "daji/IntentChunk/v1", 4, 1);

#[test]
fn a_message_with_a_foreign_format_tag_is_refused_on_receive() {
    let graph = unique_graph("fmt");
    let _clean = CleanGraph(graph.clone());
    let t = Transport::new(&graph, "foreign-writer").unwrap();
    let p = t
        .publisher::<MislabelledChunk>(topics::INTENT_CHUNK)
        .unwrap();
    let mut echo = spawn_echo(topics::INTENT_CHUNK, &graph, 1, 5);
    while echo.try_wait().unwrap().is_none() {
        p.publish_with(|c| c.chunk_index = 1).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = echo.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("topic 'intent_chunk': received a message of another layout"),
        "{err}"
    );
    assert!(err.contains("got message kind 4 version 1"), "{err}");
}
