//! The figures velmap draws (PNG, SVG or PDF by the path's extension, see
//! [`super::plot::save_figure`]), each a function of plain data and an output path.
//!
//! They redraw the paper's figures from a run's products: the velocity map
//! ([`velocity_map`]), the c-scan map (Fig. cv, [`category_map`] with [`cscan_classes`]),
//! bins passed vs S/N (Fig. gapsv2, [`stacked_histogram`]), cumulative and differential
//! pass fractions (Fig. dfxb, [`pass_fraction_curves`], fed by `output::summary::pass_stats`), rotation
//! curve slices (Fig. rcs, [`curves_with_bands`]), bias and rms vs S/N (Figs. rcbias,
//! rcstdev, [`error_bar_plot`]); and for the global fit the posterior sd map ([`sd_map`]),
//! the edge-residual histogram ([`histogram`]) and rank plots ([`rank_plot`]).
//!
//! Maps are drawn on the sky in a [`MapFrame`] (spaxel `(x, y)` is value `y * nx + x`):
//! ΔRA (east to the left) and ΔDec in arcsec from the cube's WCS, with a compass, the
//! reference spaxel and the PSF (see [`super::plot::draw_map`]). Non-finite values are
//! left blank (white). Curves are
//! broken at non-finite points. Sizes are fixed per figure kind and stated on each
//! function. The primitives (font, colour maps, PNG encoding) are in [`super::plot`].

pub use super::plot::FigureFormat;
use super::plot::{
    category_colour, data_range, de, diverging, draw_map, key_width, legend_corner, map_layout,
    quantile, save_figure, sequential, text, tick_format, Area, Canvas, MapKey, FONT,
};
pub use super::sky::MapFrame;

/// How a run's figures are written: the file format, and for a mock the truth to overlay.
#[derive(Debug, Clone, Copy, Default)]
pub struct FigureOptions<'a> {
    /// PNG, SVG or PDF (`--figure-format`).
    pub format: FigureFormat,
    /// The true line-of-sight velocity of a mock, km/s relative to the reference spaxel,
    /// `nx * ny` values (NaN outside the footprint): adds the truth map, the error map and
    /// the truth curve on the rotation curves (`velmap demo`).
    pub truth: Option<&'a [f64]>,
}

impl FigureOptions<'_> {
    /// Figures in `format`, without a truth.
    pub fn new(format: FigureFormat) -> Self {
        Self {
            format,
            truth: None,
        }
    }
}
use crate::error::{Error, Result};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;

/// How a [`Series`] is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LineStyle {
    /// A solid line.
    #[default]
    Solid,
    /// A dashed line.
    Dashed,
    /// Markers only.
    Points,
    /// A solid line with markers.
    LinePoints,
}

/// One labelled curve, optionally with error bars and credible bands.
#[derive(Debug, Clone, Default)]
pub struct Series {
    /// Legend label (empty: not in the legend).
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// Symmetric 1-σ error bar per point (same unit as `y`).
    pub yerr: Option<Vec<f64>>,
    /// Lower and upper edges of a 68% band, per point.
    pub band68: Option<(Vec<f64>, Vec<f64>)>,
    /// Lower and upper edges of a 95% band, per point.
    pub band95: Option<(Vec<f64>, Vec<f64>)>,
    pub style: LineStyle,
    /// Palette index (see [`super::plot::category_colour`]); `None` = the series' position.
    pub colour: Option<usize>,
}

impl Series {
    /// A solid line.
    pub fn line(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Self {
            label: label.into(),
            x,
            y,
            ..Default::default()
        }
    }
    /// Draw dashed.
    pub fn dashed(mut self) -> Self {
        self.style = LineStyle::Dashed;
        self
    }
    /// Draw markers only.
    pub fn points(mut self) -> Self {
        self.style = LineStyle::Points;
        self
    }
    /// Draw a line with markers.
    pub fn line_points(mut self) -> Self {
        self.style = LineStyle::LinePoints;
        self
    }
    /// Add symmetric error bars.
    pub fn with_errors(mut self, yerr: Vec<f64>) -> Self {
        self.yerr = Some(yerr);
        self
    }
    /// Add 68% and 95% bands (`(lower, upper)` each).
    pub fn with_bands(
        mut self,
        band68: (Vec<f64>, Vec<f64>),
        band95: Option<(Vec<f64>, Vec<f64>)>,
    ) -> Self {
        self.band68 = Some(band68);
        self.band95 = band95;
        self
    }
    /// Use palette colour `i`.
    pub fn colour(mut self, i: usize) -> Self {
        self.colour = Some(i);
        self
    }
    fn check(&self) -> std::result::Result<(), String> {
        let n = self.x.len();
        let bad = |what: &str, m: usize| {
            format!(
                "series '{}': {what} has {m} values for {n} x values",
                self.label
            )
        };
        if self.y.len() != n {
            return Err(bad("y", self.y.len()));
        }
        if let Some(e) = &self.yerr {
            if e.len() != n {
                return Err(bad("yerr", e.len()));
            }
        }
        for (name, b) in [("band68", &self.band68), ("band95", &self.band95)] {
            if let Some((lo, hi)) = b {
                if lo.len() != n || hi.len() != n {
                    return Err(bad(name, lo.len().min(hi.len())));
                }
            }
        }
        Ok(())
    }
    fn y_extent(&self) -> Vec<f64> {
        let mut v = self.y.clone();
        if let Some(e) = &self.yerr {
            for (y, e) in self.y.iter().zip(e) {
                v.push(y - e);
                v.push(y + e);
            }
        }
        for (lo, hi) in [&self.band68, &self.band95].into_iter().flatten() {
            v.extend(lo);
            v.extend(hi);
        }
        v
    }
}

/// One panel of [`curves_with_bands`].
#[derive(Debug, Clone, Default)]
pub struct Panel {
    pub title: String,
    pub series: Vec<Series>,
}

fn check_map(path: &Path, frame: &MapFrame, n: usize) -> Result<()> {
    let (nx, ny) = (frame.nx, frame.ny);
    if nx == 0 || ny == 0 {
        return Err(Error::output(path, "a map needs at least one spaxel"));
    }
    if n != nx * ny {
        return Err(Error::output(
            path,
            format!("the map has {n} values, not nx * ny = {nx} x {ny}"),
        ));
    }
    Ok(())
}

/// A "nice" number >= `x` of the form {1, 2, 2.5, 5} × 10^k (for colour-bar limits).
pub fn nice_ceil(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    for m in [1.0, 2.0, 2.5, 5.0, 10.0] {
        if m * p >= x * (1.0 - 1e-12) {
            return m * p;
        }
    }
    10.0 * p
}

/// The truth beside a measured velocity map (a mock's): the true map `truth` on the colour
/// range of `measured` (so the two read alike), to `truth_path`, and the error
/// `measured − truth` to `error_path` with its own title and unit label.
#[allow(clippy::too_many_arguments)]
pub fn truth_and_error_maps(
    truth_path: &Path,
    error_path: &Path,
    frame: &MapFrame,
    measured: &[f64],
    truth: &[f64],
    error_title: &str,
    error_unit: &str,
) -> Result<()> {
    let abs: Vec<f64> = measured.iter().map(|v| v.abs()).collect();
    velocity_map(
        truth_path,
        frame,
        truth,
        &frame.title("true velocity (the mock's input)"),
        "velocity relative to the reference (km/s)",
        Some(nice_ceil(quantile(&abs, 0.98))),
    )?;
    let err: Vec<f64> = measured.iter().zip(truth).map(|(m, t)| m - t).collect();
    velocity_map(error_path, frame, &err, error_title, error_unit, None)
}

/// A velocity map (diverging colour map symmetric about 0, blue approaching, red
/// receding), with a colour bar in `unit` and `title`. `values` has `nx * ny` entries
/// (NaN = blank). The colour range is ±`limit`, or by default ± the 98th percentile of
/// |v| rounded up to a nice number. Drawn on the sky of `frame` (its `nx * ny` grid); size
/// about 830 × 720 pixels for a square map ([`super::plot::map_layout`]).
pub fn velocity_map(
    path: &Path,
    frame: &MapFrame,
    values: &[f64],
    title: &str,
    unit: &str,
    limit: Option<f64>,
) -> Result<()> {
    check_map(path, frame, values.len())?;
    let abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
    let lim = limit
        .filter(|l| l.is_finite() && *l > 0.0)
        .unwrap_or_else(|| nice_ceil(quantile(&abs, 0.98)));
    let cmap = |t: f64| diverging(2.0 * t - 1.0);
    let key = MapKey::Bar {
        lo: -lim,
        hi: lim,
        unit,
        cmap: &cmap,
    };
    let (size, _) = map_layout(frame, key_width(&key));
    let colour = |i: usize| {
        let v = values[i];
        v.is_finite().then(|| diverging(v / lim))
    };
    save_figure(path, size, |root| {
        draw_map(root, frame, &colour, title, &key)
    })
}

/// A map of a non-negative quantity (e.g. the posterior sd) with a sequential colour map
/// (viridis) from 0 to `max` (default: the 98th percentile, rounded up). NaN = blank.
pub fn sd_map(
    path: &Path,
    frame: &MapFrame,
    values: &[f64],
    title: &str,
    unit: &str,
    max: Option<f64>,
) -> Result<()> {
    check_map(path, frame, values.len())?;
    let hi = max
        .filter(|m| m.is_finite() && *m > 0.0)
        .unwrap_or_else(|| nice_ceil(quantile(values, 0.98)));
    let key = MapKey::Bar {
        lo: 0.0,
        hi,
        unit,
        cmap: &sequential,
    };
    let (size, _) = map_layout(frame, key_width(&key));
    let colour = |i: usize| {
        let v = values[i];
        v.is_finite().then(|| sequential(v / hi))
    };
    save_figure(path, size, |root| {
        draw_map(root, frame, &colour, title, &key)
    })
}

/// The paper's c-scan classes (Fig. cv) of a c_min map: 0 for c < 0.75, 1 for
/// 0.75 ≤ c < 1.25, 2 for 1.25 ≤ c < 2, 3 for c ≥ 2, -1 where c_min is NaN; with the
/// legend labels and the colours used for them (green through red: how loose the
/// criterion must be for the spaxel to fit).
pub fn cscan_classes(cmin: &[f64]) -> (Vec<i32>, Vec<String>, Vec<(u8, u8, u8)>) {
    let class = cmin
        .iter()
        .map(|&c| match c {
            c if !c.is_finite() => -1,
            c if c < 0.75 => 0,
            c if c < 1.25 => 1,
            c if c < 2.0 => 2,
            _ => 3,
        })
        .collect();
    let labels = ["c < 0.75", "0.75 ≤ c < 1.25", "1.25 ≤ c < 2", "c ≥ 2"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let colours = vec![
        (26, 152, 80),
        (166, 217, 106),
        (253, 174, 97),
        (215, 48, 39),
    ];
    (class, labels, colours)
}

/// A map of categories: `class[i]` in `0..labels.len()` (or -1 = blank) for each of the
/// `nx * ny` spaxels, with a legend. `colours` gives category `k` the colour
/// `colours[k]`; when shorter (or empty) the default palette fills in. Used for the c-scan
/// map and for the patch (anchor) map.
pub fn category_map(
    path: &Path,
    frame: &MapFrame,
    class: &[i32],
    labels: &[String],
    colours: &[(u8, u8, u8)],
    title: &str,
) -> Result<()> {
    check_map(path, frame, class.len())?;
    if let Some(c) = class.iter().find(|&&c| c >= labels.len() as i32) {
        return Err(Error::output(
            path,
            format!("category {c} has no label ({} labels)", labels.len()),
        ));
    }
    let palette: Vec<RGBColor> = (0..labels.len())
        .map(|k| {
            colours
                .get(k)
                .map(|&(r, g, b)| RGBColor(r, g, b))
                .unwrap_or_else(|| category_colour(k))
        })
        .collect();
    let key = MapKey::Legend {
        labels,
        colours: &palette,
    };
    let (size, _) = map_layout(frame, key_width(&key));
    let colour = |i: usize| usize::try_from(class[i]).ok().map(|k| palette[k]);
    save_figure(path, size, |root| {
        draw_map(root, frame, &colour, title, &key)
    })
}

/// Histogram bin edges from `lo` to `hi` (at least one bin) of width `width`.
fn edges(lo: f64, hi: f64, width: f64) -> Vec<f64> {
    let n = (((hi - lo) / width).ceil() as usize).max(1);
    (0..=n).map(|k| lo + k as f64 * width).collect()
}

fn bin_of(e: &[f64], v: f64) -> Option<usize> {
    if !v.is_finite() || v < e[0] || v >= e[e.len() - 1] {
        return None;
    }
    let k = ((v - e[0]) / (e[1] - e[0])).floor() as usize;
    Some(k.min(e.len() - 2))
}

/// A histogram of `values` in bins of `bin_width` over `range` (default: 0 to the
/// largest value), stacked by group: `group[i]` in `0..group_labels.len()` (out-of-range
/// groups and non-finite values are skipped). Fig. gapsv2: S/N stacked by the number of
/// bins passing (0..4). Size 820 × 560.
#[allow(clippy::too_many_arguments)]
pub fn stacked_histogram(
    path: &Path,
    values: &[f64],
    group: &[usize],
    group_labels: &[String],
    bin_width: f64,
    range: Option<(f64, f64)>,
    title: &str,
    x_label: &str,
    y_label: &str,
) -> Result<()> {
    if values.len() != group.len() {
        return Err(Error::output(
            path,
            format!("{} values but {} group indices", values.len(), group.len()),
        ));
    }
    if !(bin_width.is_finite() && bin_width > 0.0) || group_labels.is_empty() {
        return Err(Error::output(
            path,
            "a stacked histogram needs a positive bin width and at least one group",
        ));
    }
    let (lo, hi) = range.unwrap_or_else(|| {
        let m = values
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        (0.0, (m / bin_width).floor() * bin_width + bin_width)
    });
    let e = edges(lo, hi, bin_width);
    let ng = group_labels.len();
    let mut counts = vec![vec![0usize; ng]; e.len() - 1];
    for (&v, &g) in values.iter().zip(group) {
        if let (Some(b), true) = (bin_of(&e, v), g < ng) {
            counts[b][g] += 1;
        }
    }
    // Headroom above the tallest bar for the legend.
    let ymax = counts
        .iter()
        .map(|c| c.iter().sum::<usize>())
        .max()
        .unwrap_or(0)
        .max(1) as f64
        * (1.12 + 0.05 * ng as f64);
    save_figure(path, (820, 560), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, text(20.0))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(e[0]..e[e.len() - 1], 0.0..ymax)
            .map_err(de)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_label_formatter(&tick_format(e[0], e[e.len() - 1]))
            .y_label_formatter(&tick_format(0.0, ymax))
            .label_style(text(14.0))
            .axis_desc_style(text(15.0))
            .draw()
            .map_err(de)?;
        for g in 0..ng {
            let c = category_colour(g);
            let rects: Vec<_> = counts
                .iter()
                .enumerate()
                .filter(|(_, cnt)| cnt[g] > 0)
                .map(|(b, cnt)| {
                    let below: usize = cnt[..g].iter().sum();
                    Rectangle::new(
                        [(e[b], below as f64), (e[b + 1], (below + cnt[g]) as f64)],
                        c.filled(),
                    )
                })
                .collect();
            chart
                .draw_series(rects)
                .map_err(de)?
                .label(group_labels[g].clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], c.filled()));
        }
        // Bar outlines.
        chart
            .draw_series(
                counts
                    .iter()
                    .enumerate()
                    .filter(|(_, c)| c.iter().sum::<usize>() > 0)
                    .map(|(b, c)| {
                        Rectangle::new(
                            [(e[b], 0.0), (e[b + 1], c.iter().sum::<usize>() as f64)],
                            BLACK.mix(0.6).stroke_width(1),
                        )
                    }),
            )
            .map_err(de)?;
        legend(&mut chart)
    })
}

fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<
        'a,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
) -> std::result::Result<(), String> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font(text(14.0))
        .draw()
        .map_err(de)
}

/// Several labelled curves of pass fraction against S/N threshold (Fig. dfxb): typically
/// a solid cumulative and a dashed differential curve per method. The y axis runs from 0
/// to 1.05. Size 820 × 560.
pub fn pass_fraction_curves(
    path: &Path,
    curves: &[Series],
    title: &str,
    x_label: &str,
) -> Result<()> {
    check_series(path, curves)?;
    let (x0, x1) = data_range(curves.iter().map(|s| s.x.as_slice()));
    save_figure(path, (820, 560), |root| {
        draw_xy(
            root,
            curves,
            title,
            x_label,
            "fraction fit",
            (x0, x1),
            (0.0, 1.05),
            None,
            true,
            None,
        )
    })
}

/// Side-by-side panels of curves sharing one y range (Fig. rcs: rotation-curve slices
/// along the major axis and both diagonals, with 68%/95% bands and error bars as each
/// [`Series`] has them). The legend is drawn in the first panel. `top_axis` = `(factor,
/// label)` adds a second x axis on top showing `factor × x` (e.g. kpc for a radius in
/// arcsec). Size (460·panels + 40) × 520 (+ 40 with a top axis).
pub fn curves_with_bands(
    path: &Path,
    panels: &[Panel],
    title: &str,
    x_label: &str,
    y_label: &str,
    top_axis: Option<(f64, &str)>,
) -> Result<()> {
    if panels.is_empty() {
        return Err(Error::output(path, "no panel to draw"));
    }
    for p in panels {
        check_series(path, &p.series)?;
    }
    let all: Vec<&Series> = panels.iter().flat_map(|p| &p.series).collect();
    let xs: Vec<&[f64]> = all.iter().map(|s| s.x.as_slice()).collect();
    let ys: Vec<Vec<f64>> = all.iter().map(|s| s.y_extent()).collect();
    let xr = data_range(xs);
    let yr = data_range(ys.iter().map(|v| v.as_slice()));
    let w = 460 * panels.len() as u32 + 40;
    let h = if top_axis.is_some() { 560 } else { 520 };
    save_figure(path, (w, h), |root| {
        let root = root.titled(title, text(22.0)).map_err(de)?;
        let areas = root.split_evenly((1, panels.len()));
        for (k, (a, p)) in areas.iter().zip(panels).enumerate() {
            draw_xy(
                a,
                &p.series,
                &p.title,
                x_label,
                y_label,
                xr,
                yr,
                Some(0.0),
                k == 0,
                top_axis,
            )?;
        }
        Ok(())
    })
}

/// Points with error bars (and lines) for several series, e.g. bias vs median S/N or
/// rms vs median S/N (Figs. rcbias, rcstdev). `reference` draws a dashed horizontal line
/// (e.g. 0 for a bias). Size 820 × 560.
pub fn error_bar_plot(
    path: &Path,
    series: &[Series],
    title: &str,
    x_label: &str,
    y_label: &str,
    reference: Option<f64>,
) -> Result<()> {
    check_series(path, series)?;
    let xr = data_range(series.iter().map(|s| s.x.as_slice()));
    let mut ys: Vec<Vec<f64>> = series.iter().map(|s| s.y_extent()).collect();
    if let Some(r) = reference {
        ys.push(vec![r]);
    }
    let yr = data_range(ys.iter().map(|v| v.as_slice()));
    save_figure(path, (820, 560), |root| {
        draw_xy(
            root, series, title, x_label, y_label, xr, yr, reference, true, None,
        )
    })
}

fn check_series(path: &Path, s: &[Series]) -> Result<()> {
    for x in s {
        x.check().map_err(|e| Error::output(path, e))?;
    }
    Ok(())
}

/// Split `(x, y)` into runs of consecutive finite points.
fn runs(x: &[f64], y: &[f64]) -> Vec<Vec<(f64, f64)>> {
    let mut out = vec![Vec::new()];
    for (&a, &b) in x.iter().zip(y) {
        if a.is_finite() && b.is_finite() {
            out.last_mut().unwrap().push((a, b));
        } else if !out.last().unwrap().is_empty() {
            out.push(Vec::new());
        }
    }
    out.retain(|r| !r.is_empty());
    out
}

type Chart2<'a, 'b> = ChartContext<
    'a,
    Canvas<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn draw_band(
    chart: &mut Chart2,
    x: &[f64],
    lo: &[f64],
    hi: &[f64],
    c: RGBColor,
    alpha: f64,
) -> std::result::Result<(), String> {
    let mut seg: Vec<(f64, f64, f64)> = Vec::new();
    let flush =
        |seg: &mut Vec<(f64, f64, f64)>, chart: &mut Chart2| -> std::result::Result<(), String> {
            if seg.len() >= 2 {
                let mut pts: Vec<(f64, f64)> = seg.iter().map(|p| (p.0, p.1)).collect();
                pts.extend(seg.iter().rev().map(|p| (p.0, p.2)));
                chart
                    .draw_series(std::iter::once(Polygon::new(pts, c.mix(alpha).filled())))
                    .map_err(de)?;
            }
            seg.clear();
            Ok(())
        };
    for i in 0..x.len() {
        if x[i].is_finite() && lo[i].is_finite() && hi[i].is_finite() {
            seg.push((x[i], lo[i], hi[i]));
        } else {
            flush(&mut seg, chart)?;
        }
    }
    flush(&mut seg, chart)
}

#[allow(clippy::too_many_arguments)]
fn draw_xy(
    area: &Area,
    series: &[Series],
    title: &str,
    x_label: &str,
    y_label: &str,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    hline: Option<f64>,
    show_legend: bool,
    top_axis: Option<(f64, &str)>,
) -> std::result::Result<(), String> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, text(18.0))
        .margin(15)
        .x_label_area_size(50)
        .top_x_label_area_size(if top_axis.is_some() { 45 } else { 0 })
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(de)?
        .set_secondary_coord(
            top_axis.map_or(x0, |t| x0 * t.0)..top_axis.map_or(x1, |t| x1 * t.0),
            y0..y1,
        );
    if let Some((f, label)) = top_axis {
        let fmt = tick_format(x0 * f, x1 * f);
        chart
            .configure_secondary_axes()
            .x_desc(label)
            .x_label_formatter(&|v| fmt(v))
            .label_style(text(13.0))
            .axis_desc_style(text(14.0))
            .draw()
            .map_err(de)?;
    }
    chart
        .configure_mesh()
        .light_line_style(BLACK.mix(0.04))
        .bold_line_style(BLACK.mix(0.1))
        .x_desc(x_label)
        .y_desc(y_label)
        .x_label_formatter(&tick_format(x0, x1))
        .y_label_formatter(&tick_format(y0, y1))
        .label_style(text(14.0))
        .axis_desc_style(text(15.0))
        .draw()
        .map_err(de)?;
    if let Some(h) = hline {
        if h > y0 && h < y1 {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x0, h), (x1, h)],
                    6,
                    4,
                    BLACK.mix(0.5).stroke_width(1),
                ))
                .map_err(de)?;
        }
    }
    // Bands first, so that lines and points are on top.
    for (k, s) in series.iter().enumerate() {
        let c = category_colour(s.colour.unwrap_or(k));
        if let Some((lo, hi)) = &s.band95 {
            draw_band(&mut chart, &s.x, lo, hi, c, 0.15)?;
        }
        if let Some((lo, hi)) = &s.band68 {
            draw_band(&mut chart, &s.x, lo, hi, c, 0.3)?;
        }
    }
    for (k, s) in series.iter().enumerate() {
        let c = category_colour(s.colour.unwrap_or(k));
        let style = c.stroke_width(2);
        if let Some(e) = &s.yerr {
            let bars: Vec<PathElement<(f64, f64)>> =
                s.x.iter()
                    .zip(&s.y)
                    .zip(e)
                    .filter(|((x, y), e)| x.is_finite() && y.is_finite() && e.is_finite())
                    .map(|((&x, &y), &e)| {
                        PathElement::new(vec![(x, y - e), (x, y + e)], c.stroke_width(1))
                    })
                    .collect();
            chart.draw_series(bars).map_err(de)?;
        }
        let line = matches!(
            s.style,
            LineStyle::Solid | LineStyle::LinePoints | LineStyle::Dashed
        );
        let marks =
            matches!(s.style, LineStyle::Points | LineStyle::LinePoints) || s.yerr.is_some();
        let rs = runs(&s.x, &s.y);
        if line {
            for r in &rs {
                if s.style == LineStyle::Dashed {
                    chart
                        .draw_series(DashedLineSeries::new(r.clone(), 8, 5, style))
                        .map_err(de)?;
                } else {
                    chart
                        .draw_series(LineSeries::new(r.clone(), style))
                        .map_err(de)?;
                }
            }
        }
        if marks {
            let pts: Vec<(f64, f64)> = rs.iter().flatten().copied().collect();
            chart
                .draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled())))
                .map_err(de)?;
        }
        if !s.label.is_empty() {
            // An invisible series carries the legend entry in the series' style.
            let anno = chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(de)?;
            let dashed = s.style == LineStyle::Dashed;
            anno.label(s.label.clone()).legend(move |(x, y)| {
                if dashed {
                    DashedPathElement::new(vec![(x, y), (x + 22, y)], 5, 3, style).into_dyn()
                } else if line {
                    PathElement::new(vec![(x, y), (x + 22, y)], style).into_dyn()
                } else {
                    Circle::new((x + 11, y), 4, c.filled()).into_dyn()
                }
            });
        }
    }
    let n_labels = series.iter().filter(|s| !s.label.is_empty()).count();
    if show_legend && n_labels > 0 {
        let mut pts: Vec<(f64, f64)> = Vec::new();
        for s in series {
            pts.extend(s.x.iter().copied().zip(s.y.iter().copied()));
            for (lo, hi) in [&s.band68, &s.band95].into_iter().flatten() {
                pts.extend(s.x.iter().copied().zip(lo.iter().copied()));
                pts.extend(s.x.iter().copied().zip(hi.iter().copied()));
            }
            if let Some(e) = &s.yerr {
                pts.extend(
                    s.x.iter()
                        .zip(&s.y)
                        .zip(e)
                        .flat_map(|((&x, &y), &e)| [(x, y - e), (x, y + e)]),
                );
            }
        }
        let (pw, ph) = chart.plotting_area().dim_in_pixel();
        let pos = legend_corner(&pts, (x0, x1), (y0, y1), n_labels, (pw as f64, ph as f64));
        chart
            .configure_series_labels()
            .position(pos)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font(text(14.0))
            .draw()
            .map_err(de)?;
    }
    Ok(())
}

/// A histogram of `values` in `bins` equal bins over `range` (default ±5, for
/// standardised residuals), optionally with the unit normal N(0, 1) scaled to the counts
/// (n · bin width · φ(x)) overlaid. Values outside the range are counted in the legend.
/// Size 820 × 560.
pub fn histogram(
    path: &Path,
    values: &[f64],
    bins: usize,
    range: Option<(f64, f64)>,
    title: &str,
    x_label: &str,
    normal_overlay: bool,
) -> Result<()> {
    let (lo, hi) = range.unwrap_or((-5.0, 5.0));
    if bins == 0 || !(hi > lo) {
        return Err(Error::output(
            path,
            "a histogram needs at least one bin and a non-empty range",
        ));
    }
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0usize; bins];
    let (mut outside, mut n) = (0usize, 0usize);
    for &v in values.iter().filter(|v| v.is_finite()) {
        n += 1;
        if v < lo || v >= hi {
            outside += 1;
        } else {
            counts[(((v - lo) / width) as usize).min(bins - 1)] += 1;
        }
    }
    let phi = |x: f64| (-0.5 * x * x).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let peak = if normal_overlay {
        n as f64 * width * phi(0.0)
    } else {
        0.0
    };
    let ymax = (counts.iter().copied().max().unwrap_or(0) as f64)
        .max(peak)
        .max(1.0)
        * 1.25;
    save_figure(path, (820, 560), |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, text(20.0))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(lo..hi, 0.0..ymax)
            .map_err(de)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc(x_label)
            .y_desc("count")
            .x_label_formatter(&tick_format(lo, hi))
            .y_label_formatter(&tick_format(0.0, ymax))
            .label_style(text(14.0))
            .axis_desc_style(text(15.0))
            .draw()
            .map_err(de)?;
        let c = category_colour(0);
        chart
            .draw_series(
                counts
                    .iter()
                    .enumerate()
                    .filter(|(_, &k)| k > 0)
                    .map(|(b, &k)| {
                        let x = lo + b as f64 * width;
                        Rectangle::new([(x, 0.0), (x + width, k as f64)], c.mix(0.7).filled())
                    }),
            )
            .map_err(de)?
            .label(format!("{n} values ({outside} outside the axis)"))
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 14, y + 6)], c.mix(0.7).filled())
            });
        if normal_overlay {
            let m = 400;
            let pts: Vec<(f64, f64)> = (0..=m)
                .map(|i| {
                    let x = lo + (hi - lo) * i as f64 / m as f64;
                    (x, n as f64 * width * phi(x))
                })
                .collect();
            let red = category_colour(3);
            chart
                .draw_series(LineSeries::new(pts, red.stroke_width(2)))
                .map_err(de)?
                .label("unit normal")
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], red.stroke_width(2))
                });
        }
        legend(&mut chart)
    })
}

/// Rank plots (Vehtari et al. 2021) for a few parameters: for each `(name, chains)`,
/// the draws of all chains are pooled and ranked, and each chain's rank histogram
/// (`n_bins` bins) is drawn as a step line; for well-mixed chains every histogram is
/// flat at the dashed line (draws per chain / n_bins). Panels in rows of up to three,
/// 420 × 320 pixels each.
pub fn rank_plot(
    path: &Path,
    params: &[(String, Vec<Vec<f64>>)],
    n_bins: usize,
    title: &str,
) -> Result<()> {
    if params.is_empty() || n_bins == 0 {
        return Err(Error::output(
            path,
            "a rank plot needs at least one parameter and one bin",
        ));
    }
    let mut hists = Vec::new();
    for (name, chains) in params {
        if chains.is_empty() || chains.iter().any(|c| c.is_empty()) {
            return Err(Error::output(
                path,
                format!("parameter '{name}' has a chain without draws"),
            ));
        }
        hists.push(rank_histograms(chains, n_bins));
    }
    let ncol = params.len().min(3);
    let nrow = params.len().div_ceil(ncol);
    let (w, h) = (420 * ncol as u32, 320 * nrow as u32 + 40);
    save_figure(path, (w, h), |root| {
        let root = root.titled(title, text(20.0)).map_err(de)?;
        let areas = root.split_evenly((nrow, ncol));
        for (k, ((a, (name, chains)), (hist, expected))) in
            areas.iter().zip(params).zip(&hists).enumerate()
        {
            let ymax = hist.iter().flatten().copied().fold(*expected, f64::max)
                * if k == 0 { 1.6 } else { 1.2 };
            let mut chart = ChartBuilder::on(a)
                .caption(name, text(16.0))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..n_bins as f64, 0.0..ymax)
                .map_err(de)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("rank bin")
                .y_desc("draws")
                .x_label_formatter(&|v| format!("{v:.0}"))
                .y_label_formatter(&tick_format(0.0, ymax))
                .label_style(text(12.0))
                .axis_desc_style(text(13.0))
                .draw()
                .map_err(de)?;
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, *expected), (n_bins as f64, *expected)],
                    6,
                    4,
                    BLACK.mix(0.6).stroke_width(1),
                ))
                .map_err(de)?;
            for (k, hc) in hist.iter().enumerate() {
                let c = category_colour(k);
                let mut pts = Vec::with_capacity(2 * n_bins);
                for (b, &v) in hc.iter().enumerate() {
                    pts.push((b as f64, v));
                    pts.push((b as f64 + 1.0, v));
                }
                chart
                    .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                    .map_err(de)?
                    .label(format!("chain {k}"))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
            }
            if chains.len() > 1 && k == 0 {
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK.mix(0.5))
                    .label_font((FONT, 11.0))
                    .draw()
                    .map_err(de)?;
            }
        }
        Ok(())
    })
}

/// Per-chain histograms of the pooled ranks (0-based, ties broken by chain then draw
/// order), and the count per bin a uniform rank distribution would give a chain of
/// average length. Non-finite draws rank last.
pub fn rank_histograms(chains: &[Vec<f64>], n_bins: usize) -> (Vec<Vec<f64>>, f64) {
    let mut all: Vec<(f64, usize, usize)> = Vec::new();
    for (c, ch) in chains.iter().enumerate() {
        for (d, &v) in ch.iter().enumerate() {
            all.push((if v.is_finite() { v } else { f64::INFINITY }, c, d));
        }
    }
    all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let n = all.len();
    let mut hist = vec![vec![0.0; n_bins]; chains.len()];
    for (rank, &(_, c, _)) in all.iter().enumerate() {
        let b = (rank * n_bins / n).min(n_bins - 1);
        hist[c][b] += 1.0;
    }
    (hist, n as f64 / chains.len() as f64 / n_bins as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Decode a PNG: (width, height, RGB bytes).
    fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
        let dec = png::Decoder::new(std::fs::File::open(path).unwrap());
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        buf.truncate(info.buffer_size());
        (info.width, info.height, buf)
    }

    /// Fraction of non-white pixels, and number of distinct colours.
    fn ink(buf: &[u8]) -> (f64, usize) {
        let px: Vec<&[u8]> = buf.chunks(3).collect();
        let non_white = px.iter().filter(|p| p.iter().any(|&c| c < 250)).count();
        let mut set: Vec<[u8; 3]> = px.iter().map(|p| [p[0], p[1], p[2]]).collect();
        set.sort();
        set.dedup();
        (non_white as f64 / px.len() as f64, set.len())
    }

    /// Dark (text/axis) pixels in a horizontal band of rows [y0, y1).
    fn dark_in_rows(buf: &[u8], w: u32, y0: u32, y1: u32) -> usize {
        (y0..y1)
            .flat_map(|y| (0..w).map(move |x| ((y * w + x) * 3) as usize))
            .filter(|&i| buf[i] < 100 && buf[i + 1] < 100 && buf[i + 2] < 100)
            .count()
    }

    fn disc(nx: usize, ny: usize) -> Vec<f64> {
        let (cx, cy) = (nx as f64 / 2.0, ny as f64 / 2.0);
        (0..nx * ny)
            .map(|i| {
                let (x, y) = ((i % nx) as f64 - cx, (i / nx) as f64 - cy);
                if x * x + y * y > (0.45 * nx as f64).powi(2) {
                    f64::NAN
                } else {
                    200.0 * (x / 6.0).tanh()
                }
            })
            .collect()
    }

    /// Backend pixel of the centre of spaxel `(x, y)` in a map figure of `frame`.
    fn spaxel_px(frame: &MapFrame, x: usize, y: usize) -> (u32, u32) {
        let ((u0, u1), (v0, v1), (w, h)) = crate::output::plot::sky_panel(frame);
        let (_, (left, top)) = map_layout(frame, 120);
        let (e, n) = frame.offset(x as f64, y as f64);
        (
            left + ((-e - u0) / (u1 - u0) * w as f64) as u32,
            top + ((v1 - n) / (v1 - v0) * h as f64) as u32,
        )
    }

    fn frame(nx: usize, ny: usize) -> MapFrame {
        let mut f = MapFrame::assumed(nx, ny);
        f.reference = Some((nx / 2, ny / 2));
        f.origin = ((nx / 2) as f64, (ny / 2) as f64);
        f.origin_name = "reference spaxel".into();
        f.psf = Some(crate::output::sky::Psf {
            fwhm_arcsec: 2.5,
            source: "assumed".into(),
        });
        f.object = "7991-12701".into();
        f
    }

    #[test]
    fn velocity_map_png() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(".velocity_map.png.tmp-1");
        let (nx, ny) = (34, 34);
        let v = disc(nx, ny);
        let fr = frame(nx, ny);
        velocity_map(&p, &fr, &v, "7991-12701: velocity", "km/s", None).unwrap();
        let (w, h, buf) = read_png(&p);
        let (size, _) = map_layout(&fr, 120);
        assert_eq!((w, h), size);
        let (frac, colours) = ink(&buf);
        assert!(frac > 0.3 && colours > 50, "ink {frac}, colours {colours}");
        // the title row has text
        assert!(dark_in_rows(&buf, w, 5, 40) > 50);
        // +x is west: a receding spaxel (x = 30) is on the right and red-ish, an
        // approaching one (x = 4) on the left and blue-ish
        let px = |x: usize, y: usize| {
            let (xp, yp) = spaxel_px(&fr, x, y);
            let i = ((yp * w + xp) * 3) as usize;
            (buf[i], buf[i + 1], buf[i + 2])
        };
        let (r, _, b) = px(30, 12);
        assert!(r > b + 50, "receding side not red: {r} {b}");
        let (r, _, b) = px(4, 12);
        assert!(b > r + 50, "approaching side not blue: {r} {b}");
        assert!(spaxel_px(&fr, 30, 12).0 > spaxel_px(&fr, 4, 12).0);
        assert_eq!(px(33, 0), (255, 255, 255), "masked corner not blank");
        velocity_map(&p, &fr, &v[1..], "x", "km/s", None).unwrap_err();
        // a cube rotated by 30°: the spaxels and the pixel axes turn, N stays up
        let mut rot = fr.clone();
        let (c, s) = (30f64.to_radians().cos(), 30f64.to_radians().sin());
        rot.cd_arcsec = [[-0.5 * c, 0.5 * s], [0.5 * s, 0.5 * c]];
        rot.from_wcs = true;
        let pr = dir.path().join("rotated.png");
        velocity_map(&pr, &rot, &v, "rotated by 30°", "km/s", None).unwrap();
        let (_, _, rbuf) = read_png(&pr);
        assert!(ink(&rbuf).0 > 0.2);
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&pr, Path::new(&d).join("rotated.png")).unwrap();
        }
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("velocity_map.png")).unwrap();
        }
    }

    #[test]
    fn every_format_is_valid() {
        let dir = tempfile::tempdir().unwrap();
        let (nx, ny) = (20, 20);
        let v = disc(nx, ny);
        let fr = frame(nx, ny);
        for f in [FigureFormat::Png, FigureFormat::Svg, FigureFormat::Pdf] {
            let p = dir.path().join(f.file("velocity_map"));
            velocity_map(&p, &fr, &v, "7991-12701: velocity σ ≤ 5″", "km/s", None).unwrap();
            let r = dir.path().join(f.file("rc"));
            let x: Vec<f64> = (-8..=8).map(|i| i as f64 * 0.5).collect();
            let y: Vec<f64> = x.iter().map(|r| 100.0 * (r / 2.0).tanh()).collect();
            curves_with_bands(
                &r,
                &[Panel {
                    title: "major axis".into(),
                    series: vec![Series::line("v", x, y).points()],
                }],
                "rc",
                "radius (arcsec)",
                "v (km/s)",
                Some((0.73, "radius (kpc)")),
            )
            .unwrap();
            for path in [&p, &r] {
                let b = std::fs::read(path).unwrap();
                match f {
                    FigureFormat::Png => {
                        assert!(b.starts_with(b"\x89PNG\r\n\x1a\n"));
                        read_png(path);
                    }
                    FigureFormat::Svg => {
                        let s = String::from_utf8(b).unwrap();
                        assert!(s.contains("<svg") && s.trim_end().ends_with("</svg>"));
                        // well-formed enough: every opened element is closed
                        assert_eq!(s.matches("<text").count(), s.matches("</text>").count());
                        if path == &p {
                            assert!(s.contains("ΔRA") && s.contains("east left"));
                        } else {
                            assert!(s.contains("radius (kpc)"));
                        }
                    }
                    FigureFormat::Pdf => {
                        assert!(b.starts_with(b"%PDF-"));
                        assert!(b.ends_with(b"%%EOF\n"));
                        assert!(b.len() > 2000);
                    }
                }
            }
        }
        assert_eq!(
            FigureFormat::of_path(Path::new("a/b.SVG")),
            FigureFormat::Svg
        );
        assert_eq!("pdf".parse::<FigureFormat>().unwrap(), FigureFormat::Pdf);
        assert!("jpg".parse::<FigureFormat>().is_err());
    }

    #[test]
    fn sd_and_category_maps_png() {
        let dir = tempfile::tempdir().unwrap();
        let (nx, ny) = (20, 30);
        let v = disc(nx, ny);
        let fr = frame(nx, ny);
        // NaN outside the disc, 0..12 km/s inside
        let sd: Vec<f64> = v
            .iter()
            .enumerate()
            .map(|(i, v)| {
                if v.is_nan() {
                    f64::NAN
                } else {
                    (i % 13) as f64
                }
            })
            .collect();
        let p = dir.path().join("sd.png");
        sd_map(&p, &fr, &sd, "posterior sd", "km/s", None).unwrap();
        let (w, h, buf) = read_png(&p);
        assert_eq!((w, h), map_layout(&fr, 120).0);
        assert!(ink(&buf).0 > 0.15);

        let cmin: Vec<f64> = v
            .iter()
            .map(|v| {
                if v.is_nan() {
                    f64::NAN
                } else {
                    0.5 + v.abs() / 80.0
                }
            })
            .collect();
        let (class, labels, colours) = cscan_classes(&cmin);
        assert_eq!(
            class.iter().filter(|&&c| c == 3).count(),
            cmin.iter().filter(|&&c| c >= 2.0).count()
        );
        let p = dir.path().join("cscan.png");
        category_map(&p, &fr, &class, &labels, &colours, "c-scan").unwrap();
        let (w, h, buf) = read_png(&p);
        let kw = key_width(&MapKey::Legend {
            labels: &labels,
            colours: &[],
        });
        assert_eq!((w, h), map_layout(&fr, kw).0);
        let (frac, ncol) = ink(&buf);
        assert!(frac > 0.15 && ncol > 5);
        // legend text is drawn in the key area
        let key_dark: usize = (60..180)
            .flat_map(|y| ((w - kw + 30)..w).map(move |x| ((y * w + x) * 3) as usize))
            .filter(|&i| buf[i] < 100)
            .count();
        assert!(key_dark > 50, "legend text missing ({key_dark})");
        let bad = vec![7; nx * ny];
        assert!(category_map(&p, &fr, &bad, &labels, &[], "x").is_err());
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("cscan.png")).unwrap();
        }
    }

    #[test]
    fn stacked_histogram_png() {
        let dir = tempfile::tempdir().unwrap();
        let snr: Vec<f64> = (0..500).map(|i| 2.0 + (i as f64 * 0.37) % 20.0).collect();
        let passed: Vec<usize> = snr.iter().map(|s| ((s / 4.0) as usize).min(4)).collect();
        let labels: Vec<String> = (0..5).map(|k| format!("{k} bins")).collect();
        let p = dir.path().join("gaps.png");
        stacked_histogram(
            &p,
            &snr,
            &passed,
            &labels,
            1.0,
            None,
            "bins passed vs S/N",
            "S/N",
            "spaxels",
        )
        .unwrap();
        let (w, h, buf) = read_png(&p);
        assert_eq!((w, h), (820, 560));
        let (frac, ncol) = ink(&buf);
        assert!(frac > 0.1 && ncol > 5, "{frac} {ncol}");
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("gaps.png")).unwrap();
        }
    }

    #[test]
    fn curves_png() {
        let dir = tempfile::tempdir().unwrap();
        let t: Vec<f64> = (0..15).map(|i| i as f64 + 2.0).collect();
        let cum: Vec<f64> = t.iter().map(|x| 1.0 - (-x / 4.0).exp()).collect();
        let diff: Vec<f64> = t.iter().map(|x| 1.0 - (-x / 3.0).exp()).collect();
        let curves = vec![
            Series::line("anchors, cumulative", t.clone(), cum.clone()).colour(0),
            Series::line("anchors, differential", t.clone(), diff.clone())
                .dashed()
                .colour(0),
            Series::line(
                "centre, cumulative",
                t.clone(),
                cum.iter().map(|c| c * 0.9).collect(),
            )
            .colour(1),
        ];
        let p = dir.path().join("dfxb.png");
        pass_fraction_curves(&p, &curves, "pass fractions", "S/N threshold T").unwrap();
        let (w, h, buf) = read_png(&p);
        assert_eq!((w, h), (820, 560));
        assert!(ink(&buf).1 > 10);
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("dfxb.png")).unwrap();
        }

        let r: Vec<f64> = (-12..=12).map(|i| i as f64).collect();
        let v: Vec<f64> = r.iter().map(|r| 200.0 * (r / 4.0).tanh()).collect();
        let mk = |d: f64| r.iter().zip(&v).map(|(_, v)| v + d).collect::<Vec<_>>();
        let panel = |name: &str| Panel {
            title: name.into(),
            series: vec![
                Series::line("posterior mean", r.clone(), v.clone())
                    .with_bands((mk(-10.0), mk(10.0)), Some((mk(-20.0), mk(20.0)))),
                Series::line("local map", r.clone(), mk(3.0))
                    .points()
                    .with_errors(vec![8.0; r.len()])
                    .colour(1),
                Series::line("truth", r.clone(), v.clone())
                    .dashed()
                    .colour(7),
            ],
        };
        let p = dir.path().join("rcs.png");
        curves_with_bands(
            &p,
            &[
                panel("major axis"),
                panel("diagonal 1"),
                panel("diagonal 2"),
            ],
            "slices",
            "r (spaxel)",
            "v (km/s)",
            None,
        )
        .unwrap();
        let (w, h, buf) = read_png(&p);
        assert_eq!((w, h), (460 * 3 + 40, 520));
        assert!(ink(&buf).0 > 0.05);
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("rcs.png")).unwrap();
        }

        let s = vec![
            Series::line(
                "iterative",
                vec![4.0, 7.0, 12.0, 20.0],
                vec![0.004, -0.002, 0.001, 0.0],
            )
            .line_points()
            .with_errors(vec![0.003, 0.002, 0.001, 0.001]),
            Series::line(
                "spline",
                vec![4.0, 7.0, 12.0, 20.0],
                vec![-0.03, -0.015, -0.008, -0.003],
            )
            .line_points()
            .with_errors(vec![0.004, 0.002, 0.001, 0.001]),
        ];
        let p = dir.path().join("bias.png");
        error_bar_plot(&p, &s, "bias vs S/N", "median S/N", "κ", Some(0.0)).unwrap();
        assert_eq!(read_png(&p).0, 820);
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("bias.png")).unwrap();
        }
        let mut bad = s.clone();
        bad[0].yerr = Some(vec![1.0]);
        assert!(error_bar_plot(&p, &bad, "x", "x", "y", None).is_err());
    }

    #[test]
    fn histogram_and_rank_png() {
        let dir = tempfile::tempdir().unwrap();
        // deterministic pseudo-normal values (sum of uniforms)
        let mut state = 12345u64;
        let mut u = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let z: Vec<f64> = (0..3000)
            .map(|_| (0..12).map(|_| u()).sum::<f64>() - 6.0)
            .collect();
        let p = dir.path().join("resid.png");
        histogram(
            &p,
            &z,
            50,
            None,
            "edge residuals",
            "standardised residual",
            true,
        )
        .unwrap();
        let (w, h, buf) = read_png(&p);
        assert_eq!((w, h), (820, 560));
        assert!(ink(&buf).0 > 0.05);
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("resid.png")).unwrap();
        }

        let chains: Vec<Vec<f64>> = (0..4).map(|_| (0..400).map(|_| u()).collect()).collect();
        let (hist, expected) = rank_histograms(&chains, 20);
        assert_eq!(expected, 20.0);
        assert_eq!(hist.iter().flatten().sum::<f64>(), 1600.0);
        // a shifted chain has its ranks piled at the top
        let mut shifted = chains.clone();
        for v in &mut shifted[3] {
            *v += 10.0;
        }
        let (hs, _) = rank_histograms(&shifted, 20);
        assert_eq!(hs[3][19], 80.0);
        assert_eq!(hs[3][0], 0.0);
        let params = vec![
            ("v[12]".to_string(), chains.clone()),
            ("tau_kms".to_string(), shifted),
            ("s".to_string(), chains),
        ];
        let p = dir.path().join("rank.png");
        rank_plot(&p, &params, 20, "rank plots").unwrap();
        let (w, h, buf) = read_png(&p);
        assert_eq!((w, h), (1260, 360));
        assert!(ink(&buf).1 > 5);
        if let Some(d) = std::env::var_os("VELMAP_KEEP_PNG") {
            std::fs::copy(&p, Path::new(&d).join("rank.png")).unwrap();
        }
    }

    #[test]
    fn degenerate_inputs_draw_without_panicking() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.png");
        let nan = vec![f64::NAN; 12];
        let f43 = MapFrame::assumed(4, 3);
        velocity_map(&p, &f43, &nan, "nothing fit", "km/s", None).unwrap();
        sd_map(&p, &f43, &nan, "nothing", "km/s", None).unwrap();
        velocity_map(&p, &frame(1, 1), &[0.0], "one spaxel", "km/s", None).unwrap();
        let (class, labels, colours) = cscan_classes(&nan);
        category_map(&p, &f43, &class, &labels, &colours, "empty").unwrap();
        stacked_histogram(
            &p,
            &[],
            &[],
            &["0".to_string()],
            1.0,
            None,
            "empty",
            "S/N",
            "spaxels",
        )
        .unwrap();
        pass_fraction_curves(
            &p,
            &[Series::line("none", vec![1.0, 2.0], vec![f64::NAN; 2])],
            "t",
            "T",
        )
        .unwrap();
        curves_with_bands(
            &p,
            &[Panel {
                title: "empty".into(),
                series: vec![],
            }],
            "t",
            "r",
            "v",
            None,
        )
        .unwrap();
        error_bar_plot(
            &p,
            &[Series::line("one", vec![3.0], vec![0.5]).with_errors(vec![0.1])],
            "t",
            "x",
            "y",
            None,
        )
        .unwrap();
        histogram(&p, &[], 10, None, "t", "z", true).unwrap();
        rank_plot(
            &p,
            &[("a".into(), vec![vec![1.0; 5], vec![1.0; 5]])],
            4,
            "ties",
        )
        .unwrap();
        assert!(velocity_map(&p, &MapFrame::assumed(0, 3), &[], "t", "u", None).is_err());
        assert!(rank_plot(&p, &[("a".into(), vec![vec![]])], 4, "t").is_err());
    }

    #[test]
    fn nice_numbers() {
        assert_eq!(nice_ceil(187.0), 200.0);
        assert_eq!(nice_ceil(210.0), 250.0);
        assert_eq!(nice_ceil(0.3), 0.5);
        assert_eq!(nice_ceil(100.0), 100.0);
        assert_eq!(nice_ceil(f64::NAN), 1.0);
    }
}
