//! The `holder` command's subcommands, as library functions so that tests and other binaries can
//! call them. The binary (`src/main.rs`) is the clap definition and the glue around these.

pub mod args;
pub mod bench_loop;
pub mod compare;
pub mod ctl;
pub mod loop_plot;
pub mod model;
pub mod resim;
pub mod up;
