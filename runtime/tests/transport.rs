//! The transport over real iceoryx2 shared memory (two nodes in one process; the cross-process
//! cases are in the workspace's tests/).

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use daji_msgs::{Instruction, IntentChunk, Message, RobotState};
use daji_runtime::transport::{self, event_loop, topics, Transport};

/// A test graph's name; its shared-memory files are removed when it goes out of scope
/// (declare it before the transports, so it drops after them).
struct TestGraph(String);

impl TestGraph {
    fn name(&self) -> &str {
        &self.0
    }
}

impl Drop for TestGraph {
    fn drop(&mut self) {
        let _ = transport::remove_graph_files(&self.0);
    }
}

fn graph(tag: &str) -> TestGraph {
    TestGraph(format!("rt{tag}{}", std::process::id()))
}

#[test]
fn publish_receive_sets_header_and_keeps_payload() {
    let g = graph("pr");
    let a = Transport::new(g.name(), "a").unwrap();
    let b = Transport::new(g.name(), "b").unwrap();
    let sub = b.subscriber::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    let publisher = a.publisher::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    for i in 0..3u64 {
        let seq = publisher
            .publish_with(|c| {
                c.chunk_index = 10 + i;
                c.latents[14][63] = i as f32;
            })
            .unwrap();
        assert_eq!(seq, i);
    }
    let before = daji_msgs::now_ns();
    for i in 0..3u64 {
        let m = sub.receive().unwrap().expect("queued message");
        assert_eq!(m.header.seq, i);
        assert_eq!(m.header.format, IntentChunk::FORMAT);
        assert!(m.header.stamp_ns <= before && m.header.stamp_ns > before - 5_000_000_000);
        assert_eq!(m.chunk_index, 10 + i);
        assert_eq!(m.latents[14][63], i as f32);
    }
    assert!(sub.receive().unwrap().is_none());
}

#[test]
fn publish_copies_and_keeps_a_given_stamp() {
    let g = graph("cp");
    let a = Transport::new(g.name(), "a").unwrap();
    let sub = a.subscriber::<RobotState>(topics::ROBOT_STATE).unwrap();
    let publisher = a.publisher::<RobotState>(topics::ROBOT_STATE).unwrap();
    let mut s = RobotState::zeroed();
    s.header.stamp_ns = 42;
    s.header.seq = 999; // replaced by the publisher's own sequence
    s.tick = 7;
    publisher.publish(&s).unwrap();
    let got = sub.latest().unwrap().unwrap();
    assert_eq!((got.header.stamp_ns, got.header.seq, got.tick), (42, 0, 7));
}

#[test]
fn latest_drains_to_the_newest() {
    let g = graph("lt");
    let a = Transport::new(g.name(), "a").unwrap();
    let sub = a.subscriber::<RobotState>(topics::ROBOT_STATE).unwrap();
    let publisher = a.publisher::<RobotState>(topics::ROBOT_STATE).unwrap();
    let n = RobotState::QUEUE_DEPTH as u64 + 10;
    for t in 0..n {
        publisher.publish_with(|s| s.tick = t).unwrap();
    }
    // Safe overflow: the oldest were dropped, the newest is kept.
    assert_eq!(sub.latest().unwrap().unwrap().tick, n - 1);
    assert!(sub.latest().unwrap().is_none());
}

#[test]
fn an_observer_keeps_a_burst_that_a_subscriber_drops() {
    let g = graph("ob");
    let a = Transport::new(g.name(), "a").unwrap();
    let sub = a.subscriber::<RobotState>(topics::ROBOT_STATE).unwrap();
    let obs = a.observer::<RobotState>(topics::ROBOT_STATE).unwrap();
    let publisher = a.publisher::<RobotState>(topics::ROBOT_STATE).unwrap();
    let n = transport::OBSERVER_DEPTH as u64;
    for t in 0..n {
        publisher.publish_with(|s| s.tick = t).unwrap();
    }
    let ticks = |s: &transport::Subscriber<RobotState>| {
        std::iter::from_fn(|| s.receive().unwrap().map(|m| m.tick)).collect::<Vec<_>>()
    };
    // The controller's queue keeps the newest QUEUE_DEPTH; the recorder's keeps them all.
    let d = RobotState::QUEUE_DEPTH as u64;
    assert_eq!(ticks(&sub), (n - d..n).collect::<Vec<_>>());
    assert_eq!(ticks(&obs), (0..n).collect::<Vec<_>>());
}

#[test]
fn a_subscriber_sleeps_until_notified() {
    let g = graph("wk");
    let a = Transport::new(g.name(), "a").unwrap();
    let sub = a.subscriber::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    let publisher = a.publisher::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    let t0 = Instant::now();
    assert!(
        !sub.wait(Duration::from_millis(50)),
        "no publication, no wake-up"
    );
    assert!(t0.elapsed() >= Duration::from_millis(45));
    publisher.publish_with(|_| {}).unwrap();
    assert!(sub.wait(Duration::from_secs(1)));
    assert!(sub.receive().unwrap().is_some());
}

#[test]
fn event_loop_reports_which_topic_fired() {
    let g = graph("el");
    let a = Transport::new(g.name(), "a").unwrap();
    let s1 = a.subscriber::<IntentChunk>(topics::INTENT_CHUNK).unwrap();
    let s2 = a.subscriber::<Instruction>(topics::INSTRUCTION).unwrap();
    let p2 = a.publisher::<Instruction>(topics::INSTRUCTION).unwrap();
    p2.publish(&Instruction::new(1, "wave", 0, 0).unwrap())
        .unwrap();
    let mut masks = Vec::new();
    event_loop(
        &[s1.listener(), s2.listener()],
        Duration::from_millis(20),
        |mask| {
            masks.push(mask);
            if masks.len() == 2 {
                ControlFlow::Break(())
            } else {
                ControlFlow::Continue(())
            }
        },
    )
    .unwrap();
    assert_eq!(masks, vec![0b10, 0], "instruction fired, then a timeout");
    assert_eq!(s2.receive().unwrap().unwrap().text().unwrap(), "wave");
}

#[test]
fn late_subscriber_gets_history_after_update_connections() {
    let g = graph("hi");
    let a = Transport::new(g.name(), "a").unwrap();
    let publisher = a.publisher::<Instruction>(topics::INSTRUCTION).unwrap();
    publisher
        .publish(&Instruction::new(3, "walk forward", 0, 0).unwrap())
        .unwrap();
    let b = Transport::new(g.name(), "b").unwrap();
    let sub = b.subscriber::<Instruction>(topics::INSTRUCTION).unwrap();
    publisher.update_connections().unwrap();
    let m = sub.receive().unwrap().expect("history sample");
    assert_eq!(m.text().unwrap(), "walk forward");
}

#[test]
fn names_are_validated() {
    assert!(matches!(
        Transport::new("bad name", "x"),
        Err(transport::TransportError::InvalidGraphName(_))
    ));
    assert!(matches!(
        Transport::new("ok", "bad/name"),
        Err(transport::TransportError::InvalidNodeName(_))
    ));
}
