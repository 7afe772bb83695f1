//! The `holder` command's own parts, as library functions so that tests can call them: the
//! argument types shared by its subcommands ([`args`]), the operator's requests to a running
//! holderd ([`ctl`]) and the model inspection ([`model`]). The binary (`src/main.rs`) is the clap
//! definition and the glue around these and around holder-lab (whole-system runs, the bench
//! loop, the comparison, resim) and holder-replay.

pub mod args;
pub mod ctl;
pub mod model;
