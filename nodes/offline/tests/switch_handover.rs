//! An immediate instruction switch hands over at an exact frame: DAJI-Flow (trained) driving
//! DAJI-Act in lockstep on the MuJoCo G1, the way `daji eval` runs them. Mid-chunk, the first
//! latent of the new instruction runs exactly `reach` after it was given, as frame 0 of a
//! chunk conditioned on what ran up to there; no frame is executed twice or skipped; the chunks
//! after it continue from its end.

use std::path::{Path, PathBuf};

use daji_control::act::{ActController, ActParams, Trigger};
use daji_control::controller::Controller;
use daji_control::intent::IntentSource;
use daji_flow::plan::Switch;
use daji_flow::{FlowGenerator, FlowParams};
use daji_msgs::{ExecutedIntent, CHUNK_LEN};
use daji_offline::flow_act::FlowAct;
use daji_offline::phrases::{PhrasingSet, Split};
use daji_runtime::config::Graph;
use daji_sim::G1Sim;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn flow_act(switch: Switch, reach_ns: u64) -> FlowAct {
    flow_act_blended(switch, reach_ns, 0)
}

fn flow_act_blended(switch: Switch, reach_ns: u64, blend: usize) -> FlowAct {
    let params = ActParams {
        urdf: daji_msgs::assets::g1_urdf(),
        trigger: Trigger::State,
        ..ActParams::new(root().join("models/daji-act-g1"))
    };
    let act = ActController::load(params, &root().join("configs")).unwrap();
    let p = FlowParams {
        model: root().join("models/daji-flow-g1"),
        default_instruction: "stand still".into(),
        seed: 7,
        lead_chunks: 1,
        control_hz: 50.0,
        guidance: None,
        sentence_only: false,
        switch,
        switch_blend: blend,
        understanding_check: true,
    };
    let gen = FlowGenerator::load(&p, &root()).unwrap();
    FlowAct::new(
        act,
        gen,
        PhrasingSet::Builtin(Split::Development),
        7,
        switch,
        reach_ns,
        blend,
    )
}

/// Runs `seconds` of lockstep with `script`; every tick's executed intent.
fn run(ctl: &mut FlowAct, script: &[(f64, &str)], seconds: f64) -> Vec<ExecutedIntent> {
    let g = Graph::load(&root().join("configs/g1_lockstep.toml"), &|_, _, _| Ok(())).unwrap();
    let cfg = daji_sim::node::graph_sim_config(&g, None).unwrap();
    let mut sim = G1Sim::new(&cfg, &root()).unwrap();
    ctl.reset();
    ctl.script(script.iter().map(|(t, s)| (*t, s.to_string())).collect());
    let mut state = sim.state();
    let mut seen = Vec::new();
    for _ in 0..(seconds * 50.0) as usize {
        let c = ctl.step(&state).unwrap();
        seen.push(ctl.executed);
        sim.tick(Some(&c), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    seen
}

#[test]
fn an_immediate_switch_hands_over_mid_chunk_at_the_reachable_frame() {
    const DT: u64 = 20_000_000;
    let reach = 5 * DT;
    let mut ctl = flow_act(Switch::Immediate, reach);
    // Given mid-chunk (chunks start at 0, 0.3, 0.6 … s).
    let script = [(1.46, "walk forward"), (2.98, "stand still")];
    let seen = run(&mut ctl, &script, 4.5);
    assert!(
        seen.iter()
            .all(|e| IntentSource::from_u32(e.source) == Some(IntentSource::Chunk)),
        "a tick without a due latent"
    );
    for w in seen.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let same = b.chunk_index == a.chunk_index && b.frame == a.frame + 1;
        let next = b.chunk_index > a.chunk_index && b.frame == 0;
        assert!(
            same || next,
            "tick {}: chunk {} frame {} after chunk {} frame {}",
            b.tick,
            b.chunk_index,
            b.frame,
            a.chunk_index,
            a.frame
        );
    }
    for (id, (at, _)) in script.iter().enumerate() {
        let id = id as u64 + 1;
        let given = seen
            .iter()
            .position(|e| e.robot_time_ns as f64 >= at * 1e9 - DT as f64 / 2.0)
            .unwrap();
        let first = seen.iter().position(|e| e.instruction_id == id).unwrap();
        let (before, handover) = (&seen[first - 1], &seen[first]);
        assert_eq!(
            handover.robot_time_ns,
            seen[given].robot_time_ns + reach,
            "instruction {id}: hand-over {} ns after it was given",
            handover.robot_time_ns - seen[given].robot_time_ns
        );
        assert_eq!(handover.frame, 0);
        assert!(
            before.frame < CHUNK_LEN as u32 - 1,
            "instruction {id} waited for the chunk boundary"
        );
        // The timeline continues from the hand-over chunk's end with the new instruction.
        let after = &seen[first + CHUNK_LEN];
        assert_eq!(
            (after.frame, after.instruction_id, after.chunk_index),
            (0, id, handover.chunk_index + 1)
        );
        assert!(seen[first..first + 2 * CHUNK_LEN]
            .iter()
            .all(|e| e.instruction_id == id));
    }
}

#[test]
fn a_boundary_switch_waits_for_the_next_chunk() {
    let mut ctl = flow_act(Switch::Boundary, 100_000_000);
    let seen = run(&mut ctl, &[(1.46, "walk forward")], 2.5);
    let first = seen.iter().position(|e| e.instruction_id == 1).unwrap();
    assert_eq!(seen[first].frame, 0);
    assert_eq!(seen[first - 1].frame, CHUNK_LEN as u32 - 1);
    assert_eq!(seen[first].robot_time_ns, 1_500_000_000);
}

#[test]
fn a_blended_hand_over_fades_in_over_its_first_latents_only() {
    let script = [(1.46, "walk forward")];
    let plain = run(&mut flow_act(Switch::Immediate, 100_000_000), &script, 2.5);
    let blended = run(
        &mut flow_act_blended(Switch::Immediate, 100_000_000, 5),
        &script,
        2.5,
    );
    let f = plain.iter().position(|e| e.instruction_id == 1).unwrap();
    assert_eq!(
        blended.iter().position(|e| e.instruction_id == 1),
        Some(f),
        "the same hand-over frame"
    );
    // The same latents before the hand-over and from its sixth frame to the chunk's end (the
    // same chunk, generated from the same history and noise); the first five are faded in.
    for k in 0..f + CHUNK_LEN {
        let same = plain[k].latent == blended[k].latent;
        assert_eq!(same, !(f..f + 5).contains(&k), "tick {k}");
    }
}
