//! `holder-sim`: the simulated robot, patient and load cell as one process (see
//! `holder_sim::cli`).

fn main() -> std::process::ExitCode {
    holder_sim::cli::main_from(std::env::args_os())
}
