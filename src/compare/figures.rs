//! The comparison's figures, drawn with the shared primitives of [`crate::output::plot`]:
//! the map of differences, velmap against the DAP coloured by S/N bin, and the rms of the
//! differences per S/N bin beside the quoted errors.

use super::{Comparison, SNR_EDGES};
use crate::error::Result;
use crate::output::plot::{
    category_colour, data_range, de, diverging, draw_map, key_width, legend_corner, map_layout,
    quantile, save_figure, text, tick_format, MapKey,
};
use crate::output::sky::MapFrame;
use plotters::prelude::*;
use std::path::Path;

/// The S/N bin index of `snr` (None below the first edge).
fn snr_bin(snr: f64) -> Option<usize> {
    (0..SNR_EDGES.len() - 1).find(|&k| snr >= SNR_EDGES[k] && snr < SNR_EDGES[k + 1])
}

/// Map of d = (û ⊕ V) − v_DAP per spaxel (robust offset removed), symmetric colour range.
pub fn difference_map(path: &Path, c: &Comparison) -> Result<()> {
    let (nx, ny) = (c.nx, c.ny);
    let mut grid = vec![f64::NAN; nx * ny];
    for r in &c.spaxels {
        grid[r.y * nx + r.x] = r.diff_kms;
    }
    let abs: Vec<f64> = grid.iter().map(|d| d.abs()).collect();
    let lim = quantile(&abs, 0.95).max(1.0);
    let lim = if lim.is_finite() { lim } else { 1.0 };
    let cmap = |t: f64| diverging(2.0 * t - 1.0);
    let key = MapKey::Bar {
        lo: -lim,
        hi: lim,
        unit: "velmap − DAP (km/s)",
        cmap: &cmap,
    };
    // No cube header here: 0.5-arcsec spaxels assumed (said on the axes), offsets from
    // velmap's reference spaxel.
    let mut frame = MapFrame::assumed(nx, ny);
    frame.origin = (c.reference_x as f64, c.reference_y as f64);
    frame.origin_name = "reference spaxel".into();
    frame.reference = Some((c.reference_x, c.reference_y));
    let (size, _) = map_layout(&frame, key_width(&key));
    let colour = |i: usize| {
        let d = grid[i];
        d.is_finite().then(|| diverging((d / lim).clamp(-1.0, 1.0)))
    };
    let title = format!(
        "velmap − DAP, offset {:+.1} km/s removed",
        c.offset_robust_kms
    );
    save_figure(path, size, |root| {
        draw_map(root, &frame, &colour, &title, &key)
    })
}

/// velmap (û ⊕ V, DAP frame) against the DAP's velocity per compared unit, coloured by S/N bin,
/// with the 1:1 line.
pub fn scatter(path: &Path, c: &Comparison) -> Result<()> {
    let xs: Vec<f64> = c.units.iter().map(|u| u.dap_kms).collect();
    let ys: Vec<f64> = c.units.iter().map(|u| u.dap_kms + u.diff_kms).collect();
    let (lo, hi) = data_range([&xs[..], &ys[..]]);
    let size = (760u32, 640u32);
    save_figure(path, size, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(
                format!(
                    "velmap vs DAP (slope {:.3} ± {:.3} at S/N ≥ {})",
                    c.slope.slope, c.slope.slope_se, c.slope.min_snr
                ),
                text(20.0),
            )
            .margin(15)
            .x_label_area_size(55)
            .y_label_area_size(70)
            .build_cartesian_2d(lo..hi, lo..hi)
            .map_err(de)?;
        let f = tick_format(lo, hi);
        chart
            .configure_mesh()
            .x_desc("DAP STELLAR_VEL (km/s)")
            .y_desc("velmap, DAP frame, offset removed (km/s)")
            .label_style(text(14.0))
            .axis_desc_style(text(15.0))
            .x_label_formatter(&f)
            .y_label_formatter(&f)
            .draw()
            .map_err(de)?;
        chart
            .draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.stroke_width(1)))
            .map_err(de)?
            .label("1:1")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], BLACK.stroke_width(1)));
        let labels: Vec<String> = c
            .snr_bins
            .iter()
            .map(|b| format!("S/N {}", b.label))
            .collect();
        for (k, label) in labels.iter().enumerate() {
            let pts: Vec<(f64, f64)> = c
                .units
                .iter()
                .zip(xs.iter().zip(&ys))
                .filter(|(u, _)| snr_bin(u.snr) == Some(k))
                .map(|(_, (x, y))| (*x, *y))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let col = category_colour(k);
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 3, col.filled())))
                .map_err(de)?
                .label(label.clone())
                .legend(move |(x, y)| Circle::new((x + 9, y), 4, col.filled()));
        }
        let below: Vec<(f64, f64)> = c
            .units
            .iter()
            .zip(xs.iter().zip(&ys))
            .filter(|(u, _)| snr_bin(u.snr).is_none())
            .map(|(_, (x, y))| (*x, *y))
            .collect();
        if !below.is_empty() {
            chart
                .draw_series(
                    below
                        .iter()
                        .map(|p| Circle::new(*p, 2, RGBColor(160, 160, 160).filled())),
                )
                .map_err(de)?
                .label("S/N < 2")
                .legend(|(x, y)| Circle::new((x + 9, y), 3, RGBColor(160, 160, 160).filled()));
        }
        let pts: Vec<(f64, f64)> = xs.iter().copied().zip(ys.iter().copied()).collect();
        let corner = legend_corner(&pts, (lo, hi), (lo, hi), labels.len() + 2, (660.0, 560.0));
        chart
            .configure_series_labels()
            .position(corner)
            .label_font(text(13.0))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(de)
    })
}

/// Per S/N bin: rms and robust σ of the differences, and the median combined quoted error.
pub fn rms_vs_snr(path: &Path, c: &Comparison) -> Result<()> {
    let bins: Vec<(usize, &super::BinStats)> = c
        .snr_bins
        .iter()
        .enumerate()
        .filter(|(_, b)| b.n > 0)
        .collect();
    let nb = c.snr_bins.len();
    let series: [(&str, Vec<f64>); 3] = [
        (
            "rms of difference",
            bins.iter().map(|(_, b)| b.rms_diff_kms).collect(),
        ),
        (
            "robust σ (1.4826 MAD)",
            bins.iter().map(|(_, b)| b.robust_sigma_kms).collect(),
        ),
        (
            "median quoted error √(σ_velmap² + σ_DAP²)",
            bins.iter().map(|(_, b)| b.median_error_kms).collect(),
        ),
    ];
    let all: Vec<f64> = series.iter().flat_map(|s| s.1.iter().copied()).collect();
    let (_, hi) = data_range([&all[..]]);
    // Headroom above the data for the legend.
    let hi = if hi > 0.0 { 1.45 * hi } else { 1.0 };
    save_figure(path, (760, 520), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption("velmap − DAP per S/N bin", text(20.0))
            .margin(15)
            .x_label_area_size(55)
            .y_label_area_size(70)
            .build_cartesian_2d(-0.5f64..nb as f64 - 0.5, 0.0..hi)
            .map_err(de)?;
        let labels: Vec<String> = c.snr_bins.iter().map(|b| b.label.clone()).collect();
        let n = nb;
        chart
            .configure_mesh()
            .x_desc(format!(
                "S/N ({})",
                match c.snr_source {
                    super::SnrSource::Dap => "DAP SPX_SNR",
                    super::SnrSource::Velmap => "velmap SPX_SNR",
                }
            ))
            .y_desc("km/s")
            .label_style(text(14.0))
            .axis_desc_style(text(15.0))
            .x_labels(n)
            .x_label_formatter(&|v| {
                let k = v.round();
                if (v - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < labels.len() {
                    labels[k as usize].clone()
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&tick_format(0.0, hi))
            .draw()
            .map_err(de)?;
        for (s, (name, vals)) in series.iter().enumerate() {
            let pts: Vec<(f64, f64)> = bins
                .iter()
                .zip(vals)
                .filter(|(_, v)| v.is_finite())
                .map(|((k, _), v)| (*k as f64, *v))
                .collect();
            let col = category_colour(s);
            chart
                .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                .map_err(de)?
                .label(*name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], col.stroke_width(2)));
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, col.filled())))
                .map_err(de)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font(text(13.0))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(de)
    })
}
