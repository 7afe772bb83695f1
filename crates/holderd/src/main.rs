//! `holderd`: the holder service (see `holderd::cli`).

fn main() -> std::process::ExitCode {
    holderd::cli::main_from(std::env::args_os())
}
