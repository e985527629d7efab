//! The library in twenty lines: read a cube, measure its local velocity map with the
//! anchor technique, and print the rotation along the major axis.
//!
//! `cargo run --release --example map_a_cube -- CUBE.fits`
//! (for instance the cube of `velmap simulate --mock paper-2d --out m2d`).

use velmap::progress::NoProgress;
use velmap::technique::{run_map, MapConfig};

fn main() -> velmap::Result<()> {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: map_a_cube CUBE.fits");
        std::process::exit(2);
    };
    let cube = velmap::cube::read(std::path::Path::new(&path))?;
    let map = run_map(&cube, &MapConfig::default(), &NoProgress)?;
    println!(
        "{} of {} selected spaxels fit; PA {:.1}°",
        map.n_fit(),
        map.spaxels.len(),
        map.pa_deg.unwrap_or(f64::NAN)
    );
    let (_, slice) = &velmap::output::local::rotation_slices(&map)[0];
    for &(r, node) in slice {
        let s = &map.spaxels[node];
        if s.fit {
            println!(
                "r = {r:+6.1} spaxels   v = {:+7.1} ± {:5.1} km/s",
                s.v_kms, s.sigma_kms
            );
        }
    }
    Ok(())
}
