//! Runs one plugin in a process of its own for laneplay (`isolation = "process"`): laneplay
//! starts it and talks to it through a pipe and shared memory; it is not run by hand.
//! The code is `laneplay::plugin::child`.

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    std::process::exit(laneplay::plugin::child::serve(&args));
}
