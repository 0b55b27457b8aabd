//! `xfer-engine`: the same command line as `xfer` (`main.rs`, compiled a
//! second time), linked with libtorch. `xfer` hands it the commands that
//! train, load or play a network; nothing else calls it.
#[path = "main.rs"]
mod cli;

fn main() {
    cli::main()
}
