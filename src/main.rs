use clap::Parser;
use pdc_gains::cli::{run, Cli};
use std::process::ExitCode;

fn main() -> ExitCode {
    pdc_gains::blas::single_threaded();
    run(Cli::parse())
}
