//! # daji-runtime: what every daji process is built on
//!
//! - [`transport`]: typed iceoryx2 publish/subscribe with event wake-up, per-graph namespaces,
//!   stale-resource cleanup.
//! - [`arrival`]: bounded spinning just before a message that is due (the control path).
//! - [`clock`]: CLOCK_MONOTONIC in nanoseconds.
//! - [`executor`]: periodic tasks at absolute deadlines, overrun accounting, real-time settings.
//! - [`telemetry`]: timing histograms published as `NodeStatus` on the diagnostics topic.
//! - [`config`]: graph files (TOML) with errors that name file, key and expectation.
//! - [`node`]: a node process's context and readiness report.
//! - [`kind`]: a node kind (name, parameter check, run function) and typed parameter errors.
//! - [`runner`]: the [`runner::Node`] contract every node kind implements, and its runner.
//! - [`wiring`]: node ports, topic renames in graph files, and the graph's connection check.
//! - [`supervisor`]: `daji launch` — start in dependency order, respawn, orderly shutdown.
//! - [`signal`]: SIGINT/SIGTERM as a shutdown flag.
//!
//! A node implements [`runner::Node`] (parameters, ports, trigger, step); the runner loops
//! periodically ([`executor::run_periodic`]) or on its ports ([`transport::event_loop`]); the
//! step neither allocates nor logs.

pub mod arrival;
pub mod clock;
pub mod config;
pub mod executor;
pub mod kind;
pub mod logging;
pub mod node;
pub mod runner;
pub mod signal;
pub mod supervisor;
pub mod telemetry;
pub mod transport;
pub mod wiring;
