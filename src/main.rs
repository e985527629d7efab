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
    /// On an error, also print its internal form; on an internal failure (a bug), a backtrace.
    #[arg(long, global = true)]
    debug: bool,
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
    /// Compare a velmap map with a MaNGA DAP MAPS file's stellar velocities: compare.json, compare.csv, figures.
    Compare(cli::compare::CompareArgs),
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
    /// Many cubes: run a manifest (resumable, sharded), a Slurm job array, status, the table of results.
    Survey(cli::survey::SurveyArgs),
    /// Validate against mocks with known truth: the local method (paper-1d, paper-2d) or, with
    /// --global, the global fit; validation.json and figures.
    Validate(cli::validate::ValidateArgs),
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => usage_error(e),
    };
    cli::install_panic_hook(cli.debug);
    let result: velmap::Result<()> =
        cli.threads
            .install_global()
            .and_then(|()| match cli.command {
                Command::Bench(a) => cli::bench::run(a),
                Command::Info(a) => cli::info::run(a),
                Command::Compare(a) => cli::compare::run(a),
                Command::Map(a) => cli::map::run(a),
                Command::Demo(a) => cli::demo::run(a),
                Command::Fit(a) => cli::fit::run(a),
                Command::Pair(a) => cli::pair::run(a),
                Command::Redshift(a) => cli::redshift::run(a),
                Command::Simulate(a) => cli::simulate::run(a),
                Command::Survey(a) => cli::survey::run(a),
                Command::Validate(a) => cli::validate::run(a),
            });
    if let Err(e) = result {
        cli::fail(&e.to_string(), cli.debug.then(|| format!("{e:?}")));
    }
    cli::finish_stdout();
}

/// A command line clap cannot parse: `--help` and `--version` print as usual (exit 0);
/// anything else is one line (the problem and where to look), exit 2.
fn usage_error(e: clap::Error) -> ! {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        std::process::exit(
            if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                2
            } else {
                0
            },
        );
    }
    let text = e.render().to_string();
    let mut parts: Vec<&str> = Vec::new();
    for line in text.lines() {
        let t = line.trim();
        if t.starts_with("Usage:") || t.starts_with("For more information") {
            break;
        }
        if t.is_empty() || t.starts_with("tip:") {
            continue;
        }
        parts.push(t.strip_prefix("error: ").unwrap_or(t));
    }
    use clap::CommandFactory;
    let sub = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .filter(|a| Cli::command().find_subcommand(a).is_some())
        .map(|a| format!("velmap {a} --help"))
        .unwrap_or_else(|| "velmap --help".into());
    cli::fail(&format!("{} (see '{sub}')", parts.join(" ")), None);
}
