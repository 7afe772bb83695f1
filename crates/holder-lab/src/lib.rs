//! # holder-lab
//!
//! Everything that runs the whole holder stack in simulation and measures what it did, as
//! library functions the `holder` command, the tests and the benches call:
//!
//! - [`up`]: the supervisor of `holder up`: the simulator, the sensor driver and holderd as
//!   three processes with an iceoryx2 instance and a loopback UDP port of their own, started,
//!   supervised (a dead sensor driver is started again), stopped and summarised.
//! - [`metrics`]: per-run figures of a log, judged by the simulator's ground truth
//!   (`/sim/truth`), with the controller's own estimates beside them ([`metrics::RunMetrics`]).
//! - [`bench_loop`] and [`loop_plot`]: `holder bench loop`, the loop timing of the running
//!   system next to a bare reference loop measured in the same run, and its histograms.
//! - [`replay`]: the `holder replay` command: holder-replay's open-loop replay with the plot of
//!   its signals, or with `--resim` the closed loop of [`resim`], the recorded hand replayed
//!   against a changed controller through the whole system in lockstep.
//! - [`compare`]: `holder compare`, the paper's comparison of the command and servo levels over
//!   every plant and scenario, its figures and the studies further than the paper.
//! - [`plot`]: every figure of these, drawn one way (panels, axes, the PNG or SVG file, the
//!   drawing without text where no font is usable).
//!
//! Layering: above every other crate but holder-cli; it starts the other processes through the
//! `holder` binary's multi-call subcommands and reads their logs through holder-log, so it never
//! shares memory with a running controller. Nothing here is on the robot's PC: holderd,
//! holder-ft and rcm-core do not depend on it.

pub mod bench_loop;
pub mod compare;
pub mod loop_plot;
pub mod metrics;
pub mod plot;
pub mod replay;
pub mod resim;
pub mod up;
