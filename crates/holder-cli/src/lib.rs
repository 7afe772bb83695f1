//! The `holder` command's subcommands, as library functions so that tests and other binaries can
//! call them. The binary (`src/main.rs`) is the clap definition and the glue around these.

pub mod compare;
pub mod ctl;
pub mod model;
pub mod up;
