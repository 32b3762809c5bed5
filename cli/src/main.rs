//! The `laneplay` binary: all of it is the laneplay-cli library (src/lib.rs).

fn main() -> std::process::ExitCode {
    laneplay_cli::main()
}
