//! Everything `velmap map` writes for a local map: `maps.fits`, `pairs.csv`,
//! `summary.json` and the paper's figures.

use crate::consts::C_KMS;
use crate::cube::select::RejectReason;
use crate::cube::CubeMeta;
use crate::output::figures::FigureOptions;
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
    // σ² − σ_ref²: where the velocity has a value, the broadening's (FITFAILED without one).
    let mut s2 = vec![f64::NAN; n];
    let mut s2_ivar = vec![0.0; n];
    let mut s2_mask = mask.clone();
    for s in &map.spaxels {
        let i = s.index;
        if mask[i] != 0 {
            continue;
        }
        match s.dsigma2_kms2 {
            Some((v, e)) => {
                s2[i] = v;
                s2_ivar[i] = if e > 0.0 { 1.0 / (e * e) } else { 0.0 };
            }
            None => s2_mask[i] = FITFAILED,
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
        sigma2_rel_kms2: s2,
        sigma2_rel_ivar: s2_ivar,
        sigma2_rel_mask: s2_mask,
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

/// Write `maps.fits`, `pairs.csv`, `summary.json` and the figures ([`local_figures`]) of
/// `map` into `out` (under temporary names until `out` is committed).
pub fn write_local_outputs(
    map: &LocalMap,
    meta: &CubeMeta,
    figures: &FigureOptions,
    out: &mut OutputSet,
) -> Result<()> {
    let images = map_images(map, meta)?;
    write_local_maps(&out.reserve("maps.fits")?, &images)?;
    let p = out.reserve("pairs.csv")?;
    std::fs::write(&p, crate::output::pairs::pairs_csv(map))
        .map_err(|e| crate::Error::output(&p, e.to_string()))?;
    let p = out.reserve("summary.json")?;
    std::fs::write(&p, to_json(&map_summary(map, meta))?)
        .map_err(|e| crate::Error::output(&p, e.to_string()))?;
    write_local_figures(map, meta, figures, out)
}

/// The figures of a local map as PNG, by file name ([`local_figures`] for another format
/// or with a truth).
pub const LOCAL_FIGURES: &[&str] = &[
    "velocity_map.png",
    "velocity_uncertainty.png",
    "cscan_map.png",
    "patches.png",
    "bins_pass_vs_snr.png",
    "pass_fraction.png",
    "rotation_curves.png",
];

/// The figures a mock's truth adds (see [`FigureOptions::truth`]).
pub const LOCAL_TRUTH_FIGURES: &[&str] = &["truth_velocity_map.png", "velocity_error_map.png"];

/// The file names of the figures [`write_local_outputs`] writes with `figures`.
pub fn local_figures(figures: &FigureOptions) -> Vec<String> {
    let truth: &[&str] = if figures.truth.is_some() {
        LOCAL_TRUTH_FIGURES
    } else {
        &[]
    };
    LOCAL_FIGURES
        .iter()
        .chain(truth)
        .map(|n| figures.format.file(n.trim_end_matches(".png")))
        .collect()
}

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

/// The sky frame of `map`'s figures: offsets from its reference spaxel.
pub fn map_frame(map: &LocalMap, meta: &CubeMeta) -> crate::output::sky::MapFrame {
    let r = &map.spaxels[map.reference];
    crate::output::sky::MapFrame::of_cube(meta, map.nx, map.ny, (r.x, r.y))
}

/// The radius axes of the rotation-curve figures for a map with `frame` at redshift `z`:
/// arcsec per spaxel, the x label, and the top kpc axis when `z` is known.
pub fn radius_axes(
    frame: &crate::output::sky::MapFrame,
    z: Option<f64>,
) -> (f64, String, Option<(f64, String)>) {
    let s = frame.spaxel_arcsec();
    let kpc = z
        .map(crate::output::sky::kpc_per_arcsec)
        .filter(|k| k.is_finite() && *k > 0.0)
        .map(|k| {
            (
                k,
                format!(
                    "radius (kpc; z = {:.4}, flat ΛCDM H0 = {}, Ωm = {})",
                    z.unwrap_or(0.0),
                    crate::output::sky::H0_KMS_MPC,
                    crate::output::sky::OMEGA_M
                ),
            )
        });
    (
        s,
        "radius along the slice (arcsec; + toward the slice's PA)".to_string(),
        kpc,
    )
}

/// Draw the paper's figures for `map` into `out`: the velocity map and its uncertainty,
/// the c-scan map (Fig. cv), the patch map, bins passed vs S/N (Fig. gapsv2), pass
/// fractions vs S/N (Fig. dfxb) and the rotation-curve slices (Fig. rcs); with a truth
/// (a mock), also the truth map, the error map (measured − truth) and the truth on the
/// rotation curves. Maps are on the sky ([`map_frame`]); radii in arcsec (and kpc when the
/// map's redshift is known).
pub fn write_local_figures(
    map: &LocalMap,
    meta: &CubeMeta,
    figures: &FigureOptions,
    out: &mut OutputSet,
) -> Result<()> {
    use crate::output::figures as fig;
    let (nx, ny) = (map.nx, map.ny);
    let frame = map_frame(map, meta);
    let name = |stem: &str| figures.format.file(stem);
    let label = format!("{} + {}", map.config.smooth.kind, map.config.technique);
    let vel = on_grid(map, |s| if s.fit { s.v_kms } else { f64::NAN });
    fig::velocity_map(
        &out.reserve(&name("velocity_map"))?,
        &frame,
        &vel,
        &frame.title(&format!("velocity ({label})")),
        "velocity relative to the reference (km/s)",
        None,
    )?;
    let sig = on_grid(map, |s| if s.fit { s.sigma_kms } else { f64::NAN });
    fig::sd_map(
        &out.reserve(&name("velocity_uncertainty"))?,
        &frame,
        &sig,
        &frame.title(&format!("velocity uncertainty, 1σ ({label})")),
        "1σ uncertainty (km/s)",
        None,
    )?;
    if let Some(truth) = figures.truth.filter(|t| t.len() == nx * ny) {
        fig::truth_and_error_maps(
            &out.reserve(&name("truth_velocity_map"))?,
            &out.reserve(&name("velocity_error_map"))?,
            &frame,
            &vel,
            truth,
            &frame.title(&format!("error: measured − true velocity ({label})")),
            "measured − true (km/s)",
        )?;
    }

    let cmin = on_grid(map, |s| s.c_min);
    let (class, labels, colours) = fig::cscan_classes(&cmin);
    fig::category_map(
        &out.reserve(&name("cscan_map"))?,
        &frame,
        &class,
        &labels,
        &colours,
        &frame.title(&format!(
            "c-scan: smallest c with ≥ 2 bins passing ({label})"
        )),
    )?;

    let patch: Vec<i32> = on_grid(map, |s| s.patch as f64)
        .iter()
        .map(|p| if p.is_finite() { *p as i32 } else { -1 })
        .collect();
    let names: Vec<String> = map.anchors.iter().map(|a| a.name.clone()).collect();
    fig::category_map(
        &out.reserve(&name("patches"))?,
        &frame,
        &patch,
        &names,
        &[],
        &frame.title("anchor patches"),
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
        &out.reserve(&name("bins_pass_vs_snr"))?,
        &snr,
        &group,
        &glabels,
        1.0,
        None,
        &frame.title(&format!(
            "bins passing the criterion (c = {}) vs S/N ({label})",
            map.config.pair.crit_scale
        )),
        "S/N (DER_SNR)",
        "spaxels",
    )?;

    let stats = crate::output::summary::pass_stats(map);
    let t: Vec<f64> = stats.cumulative.iter().map(|c| c.snr_min).collect();
    let cum: Vec<f64> = stats.cumulative.iter().map(|c| c.fit_fraction).collect();
    let diff: Vec<f64> = stats.per_snr_bin.iter().map(|b| b.fit_fraction).collect();
    fig::pass_fraction_curves(
        &out.reserve(&name("pass_fraction"))?,
        &[
            fig::Series::line(format!("S/N ≥ T ({label})"), t.clone(), cum).colour(0),
            fig::Series::line(format!("T ≤ S/N < T+1 ({label})"), t, diff)
                .dashed()
                .colour(1),
        ],
        &frame.title("fraction of spaxels fit (≥ 2 bins pass)"),
        "S/N threshold T",
    )?;

    let (arcsec, x_label, kpc) = radius_axes(&frame, map.redshift);
    let panels: Vec<fig::Panel> = rotation_slices(map)
        .into_iter()
        .map(|(title, nodes)| {
            let fit: Vec<&(f64, usize)> =
                nodes.iter().filter(|(_, n)| map.spaxels[*n].fit).collect();
            let x = fit.iter().map(|(r, _)| r * arcsec).collect();
            let y = fit.iter().map(|(_, n)| map.spaxels[*n].v_kms).collect();
            let e = fit.iter().map(|(_, n)| map.spaxels[*n].sigma_kms).collect();
            let mut series = vec![fig::Series::line(format!("{label} (1σ)"), x, y)
                .with_errors(e)
                .points()
                .colour(0)];
            if let Some(truth) = figures.truth.filter(|t| t.len() == nx * ny) {
                series.push(
                    fig::Series::line(
                        "truth",
                        nodes.iter().map(|(r, _)| r * arcsec).collect(),
                        nodes
                            .iter()
                            .map(|(_, n)| truth[map.spaxels[*n].index])
                            .collect(),
                    )
                    .dashed()
                    .colour(3),
                );
            }
            fig::Panel { title, series }
        })
        .collect();
    fig::curves_with_bands(
        &out.reserve(&name("rotation_curves"))?,
        &panels,
        &frame.title("rotation-curve slices through the reference spaxel"),
        &x_label,
        "velocity relative to the reference (km/s)",
        kpc.as_ref().map(|(k, l)| (*k, l.as_str())),
    )?;
    Ok(())
}
