//! The `velmap` command line: parses arguments, calls the library, reports.
use clap::{Parser, Subcommand};
use velmap::cli;

#[derive(Parser)]
#[command(
    name = "velmap",
    version,
    about = "Template-free stellar velocity maps from IFU cubes"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    #[command(flatten)]
    threads: cli::common::ThreadArgs,
}

#[derive(Subcommand)]
enum Command {
    /// Time every stage (read, smooth, pair, map, graph, warm start, Laplace, NUTS) on the paper-2d mock.
    Bench(cli::bench::BenchArgs),
    /// Describe a cube or spectrum file: kind, grid, identity, spaxel selection, S/N.
    Info(cli::info::InfoArgs),
    /// Measure the local velocity map of a cube (the paper's method): maps.fits, pairs.csv, summary.json, figures.
    Map(cli::map::MapArgs),
    /// The built-in main job: simulate the paper-2d galaxy, map it, fit it, compare with the truth.
    Demo(cli::demo::DemoArgs),
    /// Fit all spaxel velocities together (argmin warm start, Laplace, NUTS): posterior maps and draws.
    Fit(cli::fit::FitArgs),
    /// The pairwise velocity difference v_B − v_A between two spectra (paper §2), per bin and direction.
    Pair(cli::pair::PairArgs),
    /// Absolute cz of each spectrum in a file against a rest-frame template.
    Redshift(cli::redshift::RedshiftArgs),
    /// Simulate a mock galaxy cube with known truth: cube.fits, truth.fits, mock.json.
    Simulate(cli::simulate::SimulateArgs),
    /// Validate against mocks with known truth: the local method (paper-1d, paper-2d) or, with
    /// --global, the global fit; validation.json and figures.
    Validate(cli::validate::ValidateArgs),
}

fn main() {
    let cli = Cli::parse();
    let result: velmap::Result<()> =
        cli.threads
            .install_global()
            .and_then(|()| match cli.command {
                Command::Bench(a) => cli::bench::run(a),
                Command::Info(a) => cli::info::run(a),
                Command::Map(a) => cli::map::run(a),
                Command::Demo(a) => cli::demo::run(a),
                Command::Fit(a) => cli::fit::run(a),
                Command::Pair(a) => cli::pair::run(a),
                Command::Redshift(a) => cli::redshift::run(a),
                Command::Simulate(a) => cli::simulate::run(a),
                Command::Validate(a) => cli::validate::run(a),
            });
    if let Err(e) = result {
        eprintln!("velmap: error: {e}");
        std::process::exit(2);
    }
}
