//! A hot standby that runs DAJI-Act's network only to take over stays exact: preparing each
//! state and following the active Act's command leaves it where ticking every state and
//! following would, so the command it computes when it has to answer is the one a standby
//! that ran every state would give — and within a few mrad of the active one's (the active
//! one's history holds its network's actions, a follower's the commands after the safety
//! layer).

use std::path::{Path, PathBuf};

use daji_control::act::{ActController, ActParams, PreparedTick, Trigger};
use daji_msgs::Rng;
use daji_msgs::{IntentChunk, Message, CHUNK_LEN};
use daji_runtime::config::Graph;
use daji_sim::G1Sim;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn controller() -> ActController {
    let params = ActParams {
        urdf: daji_msgs::assets::g1_urdf(),
        trigger: Trigger::State,
        ..ActParams::new(root().join("models/daji-act-g1"))
    };
    ActController::load(params, &root().join("configs")).unwrap()
}

#[test]
fn a_standby_that_prepares_and_follows_computes_the_active_ones_commands() {
    // Only the sim node's config is used (and checked by graph_sim_config).
    let g = Graph::load(&root().join("configs/g1_lockstep.toml"), &|_, _, _| Ok(())).unwrap();
    let cfg = daji_sim::node::graph_sim_config(&g, None).unwrap();
    let mut sim = G1Sim::new(&cfg, &root()).unwrap();
    let (mut active, mut standby, mut eager) = (controller(), controller(), controller());
    let dt = active.dt_ns();
    let mut rng = Rng::new(3);
    let mut state = sim.state();
    let (mut next_chunk, mut index) = (state.robot_time_ns, 0);
    let (mut checked, mut max_diff, mut from_active) = (0, 0f32, 0f32);
    for k in 0..300u64 {
        while next_chunk <= state.robot_time_ns + dt {
            let mut c = IntentChunk::zeroed();
            c.chunk_index = index;
            c.first_frame_ns = next_chunk;
            c.latents
                .iter_mut()
                .flatten()
                .for_each(|v| *v = 0.3 * rng.gaussian() as f32);
            active.push_chunk(&c).unwrap();
            standby.push_chunk(&c).unwrap();
            eager.push_chunk(&c).unwrap();
            index += 1;
            next_chunk += CHUNK_LEN as u64 * dt;
        }
        let a = active.tick(&state);
        let e = eager.tick(&state);
        let prepared = standby.prepare(&state);
        if k % 7 == 6 {
            // The standby has to answer this one: its own network run.
            let b = standby.finish(prepared);
            for ((ma, me), mb) in a
                .command
                .motors
                .iter()
                .zip(&e.command.motors)
                .zip(&b.command.motors)
            {
                max_diff = max_diff.max((me.q - mb.q).abs());
                from_active = from_active.max((ma.q - mb.q).abs());
            }
            assert_eq!(b.command.state_tick, a.command.state_tick);
            checked += 1;
        } else {
            assert!(
                matches!(prepared, PreparedTick::Network(_)),
                "a latent was due"
            );
        }
        // Either way the peer's command is what ran: both standbys follow it.
        let action = standby.targets_to_action(&a.command.motors.map(|m| m.q));
        standby.executed_instead(&action, &a.command);
        eager.executed_instead(&action, &a.command);
        sim.tick(Some(&a.command), (sim.sim_time() * 1e9).round() as u64);
        state = sim.state();
    }
    assert!(checked >= 40);
    assert!(
        max_diff < 1e-6,
        "lazy and eager standby differ by {max_diff} rad"
    );
    assert!(from_active < 0.02, "standby vs active: {from_active} rad");
    eprintln!("standby vs active: largest difference {from_active:.4} rad");
}
