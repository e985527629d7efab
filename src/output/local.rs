//! Everything `velmap map` writes for a local map: `maps.fits`, `pairs.csv`,
//! `summary.json` and the paper's figures.

use crate::consts::C_KMS;
use crate::cube::select::RejectReason;
use crate::cube::CubeMeta;
use crate::output::images::Card;
use crate::output::maps::{
    write_local_maps, DiscGeometry, LocalMapImages, DISCONNECTED, FITFAILED, NEARBOUND, NOCOV,
    NOVALUE,
};
use crate::output::summary::{map_summary, to_json};
use crate::output::OutputSet;
use crate::technique::LocalMap;
use crate::Result;

/// The files a local map run writes, relative to its output directory.
pub const LOCAL_OUTPUTS: &[&str] = &["maps.fits", "pairs.csv", "summary.json"];

/// The map images of `map` on its spatial grid.
pub fn map_images<'a>(map: &LocalMap, meta: &'a CubeMeta) -> Result<LocalMapImages<'a>> {
    let n = map.nx * map.ny;
    let mut vel = vec![f64::NAN; n];
    let mut ivar = vec![0.0; n];
    let mut mask = vec![NOCOV; n];
    let mut snr = vec![f64::NAN; n];
    let mut nbp = vec![-1; n];
    let mut cmin = vec![f64::NAN; n];
    let mut patch = vec![-1; n];
    let mut crlb = vec![f64::NAN; n];
    let mut binid = vec![-1; n];
    for r in &map.selection.rejections {
        mask[r.index] = if r.reason == RejectReason::NoGoodPixels {
            NOCOV
        } else {
            NOVALUE
        };
        snr[r.index] = r.snr.unwrap_or(f64::NAN);
    }
    for (k, s) in map.spaxels.iter().enumerate() {
        let i = s.index;
        binid[i] = k as i32;
        snr[i] = s.snr;
        nbp[i] = s.n_bins_pass as i32;
        cmin[i] = if s.c_min.is_finite() {
            s.c_min
        } else {
            f64::NAN
        };
        patch[i] = s.patch as i32;
        crlb[i] = if s.crlb_kms.is_finite() {
            s.crlb_kms
        } else {
            f64::NAN
        };
        if s.fit {
            vel[i] = s.v_kms;
            ivar[i] = if s.sigma_kms > 0.0 {
                1.0 / (s.sigma_kms * s.sigma_kms)
            } else {
                0.0
            };
            mask[i] = 0;
        } else {
            let mut m = FITFAILED;
            if s.at_edge {
                m |= NEARBOUND;
            }
            if s.anchor_failed {
                m = DISCONNECTED | (m & NEARBOUND);
            }
            mask[i] = m;
        }
    }
    let r = &map.spaxels[map.reference];
    let config_json = serde_json::to_string(&map.config)
        .map_err(|e| crate::Error::data(format!("cannot serialise the configuration: {e}")))?;
    Ok(LocalMapImages {
        meta,
        nx: map.nx,
        ny: map.ny,
        vel_kms: vel,
        vel_ivar: ivar,
        vel_mask: mask,
        snr,
        nbins_pass: nbp,
        cmin,
        patch,
        crlb_kms: crlb,
        binid,
        disc: map.moments.as_ref().map(|m| DiscGeometry {
            pa_deg: map.pa_deg.unwrap_or(m.pa_deg),
            inclination_deg: m.axis_ratio.clamp(0.0, 1.0).acos().to_degrees(),
        }),
        ref_xy: (r.x, r.y),
        ref_cz_kms: map.redshift.map(|z| z * C_KMS),
        config_json,
        extra_primary: vec![
            Card::str(
                "TECHNIQ",
                map.config.technique.to_string(),
                "velmap technique",
            ),
            Card::str(
                "SMOOTH",
                map.config.smooth.kind.to_string(),
                "velmap smoother",
            ),
            Card::float("CRITSCAL", map.config.pair.crit_scale, "criterion scale c"),
        ],
    })
}

/// Write `maps.fits`, `pairs.csv`, `summary.json` and the figures ([`LOCAL_FIGURES`]) of `map` into `out`
/// (under temporary names until `out` is committed).
pub fn write_local_outputs(map: &LocalMap, meta: &CubeMeta, out: &mut OutputSet) -> Result<()> {
    let images = map_images(map, meta)?;
    write_local_maps(&out.reserve("maps.fits")?, &images)?;
    let p = out.reserve("pairs.csv")?;
    std::fs::write(&p, crate::output::pairs::pairs_csv(map))
        .map_err(|e| crate::Error::output(&p, e.to_string()))?;
    let p = out.reserve("summary.json")?;
    std::fs::write(&p, to_json(&map_summary(map, meta))?)
        .map_err(|e| crate::Error::output(&p, e.to_string()))?;
    write_local_figures(map, out)
}

/// The figures of a local map, by file name.
pub const LOCAL_FIGURES: &[&str] = &[
    "velocity_map.png",
    "cscan_map.png",
    "patches.png",
    "bins_pass_vs_snr.png",
    "pass_fraction.png",
    "rotation_curves.png",
];

/// Per-spaxel values of `map` scattered onto its `nx * ny` grid (NaN elsewhere).
pub fn on_grid(map: &LocalMap, value: impl Fn(&crate::technique::SpaxelResult) -> f64) -> Vec<f64> {
    let mut g = vec![f64::NAN; map.nx * map.ny];
    for s in &map.spaxels {
        g[s.index] = value(s);
    }
    g
}

/// The rotation-curve slices of the paper's Fig. rcs (major axis, diagonals at ±45°): per
/// slice its title and `(signed radius in spaxels, spaxel index into map.spaxels)`.
pub fn rotation_slices(map: &LocalMap) -> Vec<(String, Vec<(f64, usize)>)> {
    let pa = map.pa_deg.or(map.moments.map(|m| m.pa_deg)).unwrap_or(0.0);
    let positions: Vec<(usize, usize)> = map.spaxels.iter().map(|s| (s.x, s.y)).collect();
    crate::technique::anchors::major_and_diagonal_slices(
        &positions,
        map.reference,
        pa,
        map.nx,
        map.ny,
    )
}

/// Draw the paper's figures for `map` into `out`: the velocity map, the c-scan map
/// (Fig. cv), the patch map, bins passed vs S/N (Fig. gapsv2), pass fractions vs S/N
/// (Fig. dfxb) and the rotation-curve slices (Fig. rcs).
pub fn write_local_figures(map: &LocalMap, out: &mut OutputSet) -> Result<()> {
    use crate::output::figures as fig;
    let (nx, ny) = (map.nx, map.ny);
    let label = format!("{} + {}", map.config.smooth.kind, map.config.technique);
    let vel = on_grid(map, |s| if s.fit { s.v_kms } else { f64::NAN });
    fig::velocity_map(
        &out.reserve("velocity_map.png")?,
        nx,
        ny,
        &vel,
        &format!("velocity ({label})"),
        "km/s",
        None,
    )?;

    let cmin = on_grid(map, |s| s.c_min);
    let (class, labels, colours) = fig::cscan_classes(&cmin);
    fig::category_map(
        &out.reserve("cscan_map.png")?,
        nx,
        ny,
        &class,
        &labels,
        &colours,
        &format!("c-scan: smallest c with ≥ 2 bins passing ({label})"),
    )?;

    let patch: Vec<i32> = on_grid(map, |s| s.patch as f64)
        .iter()
        .map(|p| if p.is_finite() { *p as i32 } else { -1 })
        .collect();
    let names: Vec<String> = map.anchors.iter().map(|a| a.name.clone()).collect();
    fig::category_map(
        &out.reserve("patches.png")?,
        nx,
        ny,
        &patch,
        &names,
        &[],
        "anchor patches",
    )?;

    let others: Vec<&crate::technique::SpaxelResult> = map
        .spaxels
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != map.reference)
        .map(|(_, s)| s)
        .collect();
    let nb = map.config.pair.n_bins;
    let snr: Vec<f64> = others.iter().map(|s| s.snr).collect();
    let group: Vec<usize> = others.iter().map(|s| s.n_bins_pass.min(nb)).collect();
    let glabels: Vec<String> = (0..=nb).map(|k| format!("{k} bins pass")).collect();
    fig::stacked_histogram(
        &out.reserve("bins_pass_vs_snr.png")?,
        &snr,
        &group,
        &glabels,
        1.0,
        None,
        &format!(
            "bins passing the criterion (c = {}) vs S/N ({label})",
            map.config.pair.crit_scale
        ),
        "S/N (DER_SNR)",
        "spaxels",
    )?;

    let stats = crate::output::summary::pass_stats(map);
    let t: Vec<f64> = stats.cumulative.iter().map(|c| c.snr_min).collect();
    let cum: Vec<f64> = stats.cumulative.iter().map(|c| c.fit_fraction).collect();
    let diff: Vec<f64> = stats.per_snr_bin.iter().map(|b| b.fit_fraction).collect();
    fig::pass_fraction_curves(
        &out.reserve("pass_fraction.png")?,
        &[
            fig::Series::line(format!("S/N ≥ T ({label})"), t.clone(), cum).colour(0),
            fig::Series::line(format!("T ≤ S/N < T+1 ({label})"), t, diff)
                .dashed()
                .colour(1),
        ],
        "fraction of spaxels fit (≥ 2 bins pass)",
        "S/N threshold T",
    )?;

    let panels: Vec<fig::Panel> = rotation_slices(map)
        .into_iter()
        .map(|(title, nodes)| {
            let fit: Vec<&(f64, usize)> =
                nodes.iter().filter(|(_, n)| map.spaxels[*n].fit).collect();
            let x = fit.iter().map(|(r, _)| *r).collect();
            let y = fit.iter().map(|(_, n)| map.spaxels[*n].v_kms).collect();
            let e = fit.iter().map(|(_, n)| map.spaxels[*n].sigma_kms).collect();
            fig::Panel {
                title,
                series: vec![fig::Series::line(label.clone(), x, y)
                    .with_errors(e)
                    .points()
                    .colour(0)],
            }
        })
        .collect();
    fig::curves_with_bands(
        &out.reserve("rotation_curves.png")?,
        &panels,
        "rotation-curve slices",
        "radius (spaxels)",
        "velocity (km/s)",
    )?;
    Ok(())
}
