//! `velmap bench [--json] [--repeat N]`: stage timings on the paper-2d mock.

use clap::Args;
use velmap::bench::{loglog_fit, run_bench, scaling, BenchConfig};

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Print the report as JSON on stdout (progress lines go to stderr).
    #[arg(long)]
    pub json: bool,
    /// Repeats of each local stage (read, smooth, pair, map); the median is reported. Default 3.
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Repeats of each global stage (graph, warm start, Laplace, NUTS); the median is reported. Default 1.
    #[arg(long, default_value_t = 1)]
    pub global_repeat: usize,
    /// Mock to simulate: a built-in name or a TOML path. Default paper-2d.
    #[arg(long, default_value = "paper-2d")]
    pub mock: String,
    /// Seed of the simulated mock's noise. Default 1.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Time only the local stages (no graph, warm start, Laplace or NUTS).
    #[arg(long)]
    pub local_only: bool,
    /// Instead of the stage table: the scaling of the anchors map with the number of spaxels
    /// (paper-2d hexagon radii 5, 7, 9, 11, 14, 18 spaxels) and with pixels per spectrum
    /// (1500, 2250, 3000, 4563 pixels at radius 9), with log-log slopes.
    #[arg(long)]
    pub scaling: bool,
    /// Instead of timing: write a synthetic MUSE-size cube (300 × 300 spaxels, 3681 linear air
    /// wavelengths 4750-9350 Å; DATA, STAT float32 and DQ int16; about 3.3 GB) to this path,
    /// for `velmap map` under `/usr/bin/time -v`. Uses `--seed`.
    #[arg(long)]
    pub write_muse_like: Option<std::path::PathBuf>,
    /// Spaxels along x and along y of the `--write-muse-like` cube (a cut-down cube for quick
    /// profiling: 30 gives 900 spaxels, 33 MB). Default 300 (MUSE WFM).
    #[arg(long, default_value_t = 300)]
    pub muse_spaxels: usize,
    /// Instead of the stage table: map the mock (anchors, iterative), then time the graph of
    /// every pair within each patch on top of the default edge sets (`velmap fit
    /// --within-patch`'s edges; about 9 (N/9)² pairs, 10-20 CPU-minutes on paper-2d), with
    /// its CPU time and the peak resident memory. Progress every 5 % on stderr.
    #[arg(long)]
    pub all_pairs: bool,
}

pub fn run(args: BenchArgs) -> velmap::Result<()> {
    let log = |s: &str| eprintln!("bench: {s}");
    if let Some(p) = &args.write_muse_like {
        if args.muse_spaxels == 0 {
            return Err(velmap::Error::config("--muse-spaxels must be at least 1"));
        }
        let cfg = velmap::bench::MuseLikeConfig {
            nx: args.muse_spaxels,
            ny: args.muse_spaxels,
            ..Default::default()
        };
        velmap::bench::write_muse_like(&cfg, args.seed, p)?;
        println!("wrote {}", p.display());
        return Ok(());
    }
    if args.all_pairs {
        let r = velmap::bench::all_pairs(&args.mock, args.seed, &log)?;
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&r)
                    .map_err(|e| velmap::Error::output("stdout", e.to_string()))?
            );
        } else {
            println!(
                "{} ({} selected spaxels, {} threads): {} edges ({} fit) in {:.1} s wall, {:.1} s CPU; peak RSS {:.2} GB",
                r.mock, r.n_selected, r.threads, r.all_pairs_edges, r.all_pairs_fit_edges,
                r.all_pairs_s, r.all_pairs_cpu_s, r.peak_rss_gb
            );
        }
        return Ok(());
    }
    if args.scaling {
        let (a, b) = scaling(
            &[9.0, 5.0, 7.0, 11.0, 14.0, 18.0],
            &[1500, 2250, 3000, 4563],
            args.repeat,
            args.seed,
            &log,
        )?;
        let fa = loglog_fit(
            &a.iter().map(|p| p.n_spaxels as f64).collect::<Vec<_>>(),
            &a.iter().map(|p| p.map_s).collect::<Vec<_>>(),
        );
        let fb = loglog_fit(
            &b.iter().map(|p| p.n_pixels as f64).collect::<Vec<_>>(),
            &b.iter().map(|p| p.map_s).collect::<Vec<_>>(),
        );
        let j = serde_json::json!({
            "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            "by_spaxels": a, "slope_spaxels": fa, "by_pixels": b, "slope_pixels": fb,
        });
        if args.json {
            println!(
                "{}",
                serde_json::to_string_pretty(&j)
                    .map_err(|e| velmap::Error::output("stdout", e.to_string()))?
            );
        } else {
            for p in a.iter().chain(&b) {
                println!(
                    "{:6} spaxels {:5} pixels {:9.3} s",
                    p.n_spaxels, p.n_pixels, p.map_s
                );
            }
            println!(
                "slope vs spaxels {:.3} ± {:.3}; vs pixels {:.3} ± {:.3}",
                fa.slope, fa.slope_se, fb.slope, fb.slope_se
            );
        }
        return Ok(());
    }
    let cfg = BenchConfig {
        repeat: args.repeat,
        global_repeat: args.global_repeat,
        mock: args.mock,
        seed: args.seed,
        local_only: args.local_only,
    };
    let r = run_bench(&cfg, &log)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&r)
                .map_err(|e| velmap::Error::output("stdout", e.to_string()))?
        );
        return Ok(());
    }
    println!("{} ({} selected spaxels, {} pixels), {} cores, {} threads; medians of {} (local) and {} (global) runs",
        r.mock, r.n_selected, r.n_pixels, r.cores, r.threads, r.repeat, r.global_repeat);
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.6}"));
    for (k, v) in [
        ("read_cube_s", format!("{:.6}", r.read_cube_s)),
        ("smooth_iterative_s", format!("{:.6}", r.smooth_iterative_s)),
        ("smooth_spline_s", format!("{:.6}", r.smooth_spline_s)),
        ("pair_s", format!("{:.6}", r.pair_s)),
        (
            "map_anchors_iterative_s",
            format!("{:.3}", r.map_anchors_iterative_s),
        ),
        (
            "map_anchors_spline_s",
            format!("{:.3}", r.map_anchors_spline_s),
        ),
        ("graph_s", opt(r.graph_s)),
        ("warmstart_s", opt(r.warmstart_s)),
        ("laplace_s", opt(r.laplace_s)),
        ("nuts_1000_s", opt(r.nuts_1000_s)),
        ("min_ess_bulk", opt(r.min_ess_bulk)),
        ("nuts_gaussian_ess_per_s", opt(r.nuts_gaussian_ess_per_s)),
        ("nuts_gaussian_draws_s", opt(r.nuts_gaussian_draws_s)),
    ] {
        println!("{k:26} {v}");
    }
    Ok(())
}
