//! The `velmap` command line: parses arguments, calls the library, reports.
mod cli;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "velmap", version, about = "Template-free stellar velocity maps from IFU cubes")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {}

fn main() {
    let cli = Cli::parse();
    let result: velmap::Result<()> = match cli.command {};
    if let Err(e) = result {
        eprintln!("velmap: error: {e}");
        std::process::exit(2);
    }
}
