//! The transport over real iceoryx2 shared memory (two nodes in one process; the cross-process
//! cases are in the workspace's tests/).

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use daji_msgs::{Instruction, IntentChunk, Message, RobotState};
use daji_runtime::arrival::ArrivalSpin;
use daji_runtime::clock::monotonic_ns;
use daji_runtime::transport::{self, event_loop, event_loop_spinning, topics, Transport};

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
    event_loop(&[&s1, &s2], Duration::from_millis(20), |mask| {
        masks.push(mask);
        if masks.len() == 2 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap();
    assert_eq!(masks, vec![0b10, 0], "instruction fired, then a timeout");
    assert_eq!(s2.receive().unwrap().unwrap().text().unwrap(), "wave");
}

/// A steady beat (a publisher thread every 150 µs, a 300 µs cap: the window is open when the
/// callback returns) is caught by polling, every message arrives, the notification behind a
/// caught message wakes nobody, and an idle topic afterwards is slept on, not spun on.
#[test]
fn event_loop_polls_for_a_message_due_on_a_steady_beat_and_not_on_an_idle_topic() {
    polls_on_a_steady_beat("sp", 150_000, 300_000);
}

/// The same with a 1 ms beat: the loop sleeps until each 300 µs window opens (a timed wake-up
/// of microsecond precision), then polls.
#[test]
fn event_loop_sleeps_until_the_window_of_a_slower_beat_opens() {
    polls_on_a_steady_beat("sw", 1_000_000, 300_000);
}

/// The beat tests busy-wait and poll: run one at a time, or they deschedule each other.
static BEAT: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn polls_on_a_steady_beat(tag: &str, period_ns: u64, cap_ns: u64) {
    let _one_at_a_time = BEAT.lock().unwrap_or_else(|e| e.into_inner());
    let g = graph(tag);
    let name = g.name().to_string();
    let a = Transport::new(g.name(), "a").unwrap();
    // An observer's deep queue: a test that is preempted must not lose messages.
    let sub = a.observer::<RobotState>(topics::ROBOT_STATE).unwrap();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    const N: u64 = 400;
    let beat = std::thread::spawn(move || {
        let b = Transport::new(&name, "b").unwrap();
        let publisher = b.publisher::<RobotState>(topics::ROBOT_STATE).unwrap();
        ready_rx.recv().unwrap();
        let mut next = monotonic_ns() + 1_000_000;
        for k in 0..N {
            // A busy wait gives a beat as steady as a loaded test machine allows.
            while monotonic_ns() < next {
                std::hint::spin_loop();
            }
            next += period_ns;
            publisher.publish_with(|s| s.tick = k).unwrap();
        }
    });
    // Polling yields the CPU between looks: at normal priority a loaded machine's other work
    // takes it for a whole time slice and nothing is caught. With SCHED_FIFO (root, or
    // CAP_SYS_NICE; the control path's `rt.fifo_priority`) the loop keeps its CPU.
    let rt = daji_runtime::executor::apply_rt(&daji_runtime::config::RtConfig {
        fifo_priority: Some(10),
        ..Default::default()
    });
    let mut spin = ArrivalSpin::new(1, cap_ns);
    let (mut got, mut stamps) = (Vec::new(), Vec::new());
    let mut empty_wakes = 0u64;
    // The longest the loop went without a callback while messages came.
    let (mut last_wake, mut longest_gap) = (None::<u64>, 0u64);
    ready_tx.send(()).unwrap();
    event_loop_spinning(&[&sub], Duration::from_millis(500), &mut spin, |mask| {
        let before = got.len();
        let now = monotonic_ns();
        if let Some(t) = last_wake {
            longest_gap = longest_gap.max(now - t);
        }
        last_wake = Some(now);
        while let Some(s) = sub.receive().unwrap() {
            got.push(s.tick);
            stamps.push(s.header.stamp_ns);
        }
        if mask != 0 && got.len() == before {
            empty_wakes += 1;
        }
        // Ends on the last message, or when 0.5 s pass without one.
        if got.last() == Some(&(N - 1)) || mask == 0 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(Duration::from_millis(500))
        }
    })
    .unwrap();
    beat.join().unwrap();
    assert!(got.windows(2).all(|w| w[0] < w[1]), "in order: {got:?}");
    assert_eq!(got.last(), Some(&(N - 1)), "the last message woke the loop");
    // A 32-message queue holds every message when the loop ran at least every 16 periods (a
    // loaded machine that deschedules it longer loses the oldest), and polling can only catch
    // what arrives on the beat, when the loop keeps its CPU.
    let on_beat = stamps
        .windows(2)
        .filter(|w| (w[1] - w[0]).abs_diff(period_ns) < 20_000)
        .count();
    if longest_gap < 16 * period_ns {
        assert_eq!(got, (0..N).collect::<Vec<_>>(), "every message");
    }
    if on_beat as u64 > N * 9 / 10 && rt.fifo_priority.is_some() {
        assert!(
            spin.caught > N / 4,
            "a steady beat is caught by polling ({} of {N})",
            spin.caught
        );
    }
    assert!(spin.spin_ns <= N * cap_ns, "each window is capped");
    // A message read before its notification came (polled, or with an earlier one in the same
    // callback) never wakes the loop a second time.
    assert_eq!(
        empty_wakes, 0,
        "wake-ups that found nothing new ({} caught by polling)",
        spin.caught
    );

    // The beat has stopped: at most one more window (the next message was due), then sleep.
    sub.clear_wakeups();
    let before = spin.spin_ns;
    let mut wakes = 0;
    event_loop_spinning(&[&sub], Duration::from_millis(10), &mut spin, |mask| {
        assert_eq!(mask, 0, "nothing is published any more");
        wakes += 1;
        if wakes == 5 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(Duration::from_millis(10))
        }
    })
    .unwrap();
    assert!(
        spin.spin_ns - before <= cap_ns,
        "an idle topic is not spun on ({} ns polled in 50 ms)",
        spin.spin_ns - before
    );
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
