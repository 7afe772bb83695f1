//! `holder-ft`: the sensor-driver process (see `holder_ft::cli`).

fn main() -> std::process::ExitCode {
    holder_ft::cli::main_from(std::env::args_os())
}
