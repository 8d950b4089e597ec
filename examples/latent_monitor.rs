//! A node of your own: prints the size of the first latent of each intent chunk. Copy it and
//! change `Params`, `ports`, `setup` and `step`. Beside a graph:
//! `cargo run --release --example latent_monitor -- GRAPH.toml NAME` (NAME: its `[[node]]`);
//! as a kind `daji launch` starts: add `node_kind::<LatentMonitor>("latent-monitor", "…")`
//! to `daji_nodes::KINDS`.
use daji_msgs::IntentChunk;
use daji_runtime::node::NodeContext;
use daji_runtime::runner::{run, Node, Step, Trigger};
use daji_runtime::transport::Subscriber;
use daji_runtime::wiring::Port;

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Params {
    /// Stop after this many chunks (0: run until Ctrl-C).
    #[serde(default)]
    exit_after: u64,
}

struct LatentMonitor {
    seen: u64,
    exit_after: u64,
}

impl Node for LatentMonitor {
    type Params = Params;
    type Ports = Subscriber<IntentChunk>;

    /// A graph file may read it from another topic: `inputs = { chunks = "…" }`.
    fn ports(_: &Params) -> Vec<Port> {
        vec![Port::input::<IntentChunk>("chunks", "intent_chunk")]
    }

    fn setup(p: Params, ctx: &mut NodeContext) -> anyhow::Result<(Self, Self::Ports)> {
        let chunks = ctx.input::<IntentChunk>("chunks")?;
        Ok((
            LatentMonitor {
                seen: 0,
                exit_after: p.exit_after,
            },
            chunks,
        ))
    }

    fn trigger<'p>(&self, chunks: &'p Self::Ports) -> Trigger<'p> {
        Trigger::on(vec![chunks])
    }

    fn step(&mut self, chunks: &Self::Ports, step: &mut Step) -> anyhow::Result<()> {
        while let Some(c) = chunks.receive()? {
            let norm = c.latents[0].iter().map(|v| v * v).sum::<f32>().sqrt();
            println!("chunk {} |z0| {norm:.4}", c.chunk_index);
            self.seen += 1;
            if self.seen == self.exit_after {
                step.finish();
                break;
            }
        }
        Ok(())
    }
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        args.len() == 3,
        "usage: latent_monitor GRAPH.toml NODE_NAME"
    );
    run::<LatentMonitor>(NodeContext::start(args[1].as_ref(), &args[2])?)
}
