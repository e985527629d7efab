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
enum Command {
    /// Describe a cube or spectrum file: kind, grid, identity, spaxel selection, S/N.
    Info(cli::info::InfoArgs),
}

fn main() {
    let cli = Cli::parse();
    let result: velmap::Result<()> = match cli.command {
        Command::Info(a) => cli::info::run(a),
    };
    if let Err(e) = result {
        eprintln!("velmap: error: {e}");
        std::process::exit(2);
    }
}
