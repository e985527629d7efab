//! Plot primitives shared by the figures: the bundled font, colour maps, PNG encoding, a
//! spaxel-map painter with its colour bar or legend, and axis-range helpers.
//!
//! Text uses DejaVu Sans from the `dejavu` crate, registered with plotters' `ab_glyph`
//! font table under the family name [`FONT`] on first use, so no system font is needed.
//! Figures are drawn into an RGB buffer and encoded with the `png` crate, so the output
//! path may have any name (the temporary names of [`crate::OutputSet`] included) and the
//! bytes are deterministic (no time chunk).

use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::OnceLock;

/// The font family every figure uses (DejaVu Sans, bundled).
pub const FONT: &str = "sans-serif";

/// A drawing area of the in-memory bitmap backend.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Register the bundled DejaVu Sans (regular, bold, oblique) as [`FONT`]; idempotent.
pub fn ensure_font() -> Result<()> {
    static DONE: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let reg = |style, bytes| {
            plotters::style::register_font(FONT, style, bytes)
                .map_err(|_| "the bundled DejaVu font is invalid".to_string())
        };
        reg(FontStyle::Normal, dejavu::sans::regular())?;
        reg(FontStyle::Bold, dejavu::sans::bold())?;
        reg(FontStyle::Oblique, dejavu::sans::oblique())?;
        reg(FontStyle::Italic, dejavu::sans::oblique())
    })
    .clone()
    .map_err(Error::data)
}

/// Draw with `draw` on a white `w × h` canvas and write it as an 8-bit RGB PNG to `path`.
pub fn save_png(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&Area) -> std::result::Result<(), String>,
) -> Result<()> {
    ensure_font()?;
    let mut buf = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE)
            .map_err(|e| Error::output(path, e.to_string()))?;
        draw(&root).map_err(|e| Error::output(path, format!("drawing failed: {e}")))?;
        root.present()
            .map_err(|e| Error::output(path, e.to_string()))?;
    }
    let file = std::fs::File::create(path).map_err(|e| Error::output(path, e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc
        .write_header()
        .map_err(|e| Error::output(path, e.to_string()))?;
    wr.write_image_data(&buf)
        .map_err(|e| Error::output(path, e.to_string()))?;
    wr.finish().map_err(|e| Error::output(path, e.to_string()))
}

/// Turn any drawing error into the `String` [`save_png`]'s closure returns.
pub fn de<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

/// A text style of [`FONT`] at `size` pixels, black.
pub fn text(size: f64) -> TextStyle<'static> {
    TextStyle::from((FONT, size).into_font()).color(&BLACK)
}

fn lerp_colour(stops: &[(u8, u8, u8)], t: f64) -> RGBColor {
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.5
    };
    let s = t * (stops.len() - 1) as f64;
    let i = (s.floor() as usize).min(stops.len() - 2);
    let f = s - i as f64;
    let (a, b) = (stops[i], stops[i + 1]);
    let m = |x: u8, y: u8| (x as f64 + (y as f64 - x as f64) * f).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

/// ColorBrewer RdBu (11 classes), blue end first.
const BU_RD: [(u8, u8, u8); 11] = [
    (0x05, 0x30, 0x61),
    (0x21, 0x66, 0xac),
    (0x43, 0x93, 0xc3),
    (0x92, 0xc5, 0xde),
    (0xd1, 0xe5, 0xf0),
    (0xf7, 0xf7, 0xf7),
    (0xfd, 0xdb, 0xc7),
    (0xf4, 0xa5, 0x82),
    (0xd6, 0x60, 0x4d),
    (0xb2, 0x18, 0x2b),
    (0x67, 0x00, 0x1f),
];

/// Viridis, sampled at nine points.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (71, 44, 122),
    (59, 81, 139),
    (44, 113, 142),
    (33, 144, 141),
    (39, 173, 129),
    (92, 200, 99),
    (170, 220, 50),
    (253, 231, 37),
];

/// Diverging colour map for velocities: `t` in [-1, 1], blue (approaching, −1) through
/// near-white (0) to red (receding, +1); RdBu reversed, as is usual for velocity fields.
pub fn diverging(t: f64) -> RGBColor {
    lerp_colour(&BU_RD, (t + 1.0) / 2.0)
}

/// Sequential colour map (viridis) for non-negative quantities: `t` in [0, 1].
pub fn sequential(t: f64) -> RGBColor {
    lerp_colour(&VIRIDIS, t)
}

/// Distinct colours for categories and curves (Tableau 10), cycling.
pub fn category_colour(i: usize) -> RGBColor {
    const C: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let c = C[i % C.len()];
    RGBColor(c.0, c.1, c.2)
}

/// The `q` quantile (0..1) of the finite values, by sorting (NaN if none).
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = (i + 1).min(v.len() - 1);
    v[i] + (v[j] - v[i]) * (pos - i as f64)
}

/// A padded `[lo, hi]` range covering the finite values of all `sets` (5% padding;
/// `[0, 1]` when there is none; a width of 1 around a single value).
pub fn data_range<'a>(sets: impl IntoIterator<Item = &'a [f64]>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for s in sets {
        for &v in s {
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 * lo.abs().max(1.0) {
        return (lo - 0.5, hi + 0.5);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Tick-label formatter for an axis from `lo` to `hi`: as many decimals as a step of about
/// a tenth of the range needs (none for steps >= 1), and no "-0".
pub fn tick_format(lo: f64, hi: f64) -> impl Fn(&f64) -> String {
    let step = ((hi - lo) / 10.0).abs();
    let dec = if !(step.is_finite() && step > 0.0) || step >= 1.0 {
        0
    } else {
        ((-step.log10()).ceil() as usize).min(6)
    };
    move |v: &f64| {
        let s = format!("{:.*}", dec, v);
        if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
            s[1..].to_string()
        } else {
            s
        }
    }
}

/// The legend corner of a chart over `x0..x1 × y0..y1` that covers the fewest of
/// `points`, for a legend of `n_labels` entries on a plot about `plot_px` pixels in size.
pub fn legend_corner(
    points: &[(f64, f64)],
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    n_labels: usize,
    plot_px: (f64, f64),
) -> SeriesLabelPosition {
    let fw = (230.0 / plot_px.0).min(0.6);
    let fh = ((n_labels as f64 * 20.0 + 16.0) / plot_px.1).min(0.8);
    let (wx, wy) = (fw * (x1 - x0), fh * (y1 - y0));
    let corners = [
        (SeriesLabelPosition::UpperRight, x1 - wx, x1, y1 - wy, y1),
        (SeriesLabelPosition::UpperLeft, x0, x0 + wx, y1 - wy, y1),
        (SeriesLabelPosition::LowerRight, x1 - wx, x1, y0, y0 + wy),
        (SeriesLabelPosition::LowerLeft, x0, x0 + wx, y0, y0 + wy),
    ];
    let mut best = (usize::MAX, SeriesLabelPosition::UpperRight);
    for (pos, a, b, c, d) in corners {
        let n = points
            .iter()
            .filter(|p| p.0 >= a && p.0 <= b && p.1 >= c && p.1 <= d)
            .count();
        if n < best.0 {
            best = (n, pos);
        }
    }
    best.1
}

/// How a colour is chosen for a map's spaxels, and what the right-hand key shows.
pub enum MapKey<'a> {
    /// A continuous colour bar from `lo` to `hi` labelled `unit`; `cmap` maps
    /// `(v - lo) / (hi - lo)` in [0, 1] to a colour.
    Bar {
        lo: f64,
        hi: f64,
        unit: &'a str,
        cmap: &'a dyn Fn(f64) -> RGBColor,
    },
    /// A legend of coloured squares with these labels (category `i` has colour `colours[i]`).
    Legend {
        labels: &'a [String],
        colours: &'a [RGBColor],
    },
}

/// Pixel size of one spaxel and the figure size for an `nx × ny` map with a key.
pub fn map_layout(nx: usize, ny: usize, key_width: u32) -> (u32, (u32, u32)) {
    let cell = (600 / nx.max(ny).max(1) as u32).clamp(3, 40);
    let (mw, mh) = (cell * nx as u32, cell * ny as u32);
    // left axis area 70, right gap 10, key, top caption 50, bottom axis 55
    (cell, (70 + mw + 10 + key_width, 50 + mh + 55))
}

/// Width of the key area for a map.
pub fn key_width(key: &MapKey) -> u32 {
    match key {
        MapKey::Bar { .. } => 120,
        MapKey::Legend { labels, .. } => {
            let longest = labels.iter().map(|l| l.chars().count()).max().unwrap_or(4) as u32;
            (40 + 9 * longest).clamp(110, 320)
        }
    }
}

/// Paint an `nx × ny` spaxel map (x right, y up, origin at the lower left, as DS9 and
/// `imshow(origin='lower')` show it): `colour(i)` gives the colour of spaxel `i = y*nx+x`,
/// or `None` to leave it blank. Draws the title, axes and the key.
pub fn draw_map(
    root: &Area,
    nx: usize,
    ny: usize,
    colour: &dyn Fn(usize) -> Option<RGBColor>,
    title: &str,
    key: &MapKey,
) -> std::result::Result<(), String> {
    let kw = key_width(key);
    let (w, _) = root.dim_in_pixel();
    let (map_area, key_area) = root.split_horizontally(w - kw);
    let mut chart = ChartBuilder::on(&map_area)
        .caption(title, text(20.0))
        .margin_right(10)
        .x_label_area_size(55)
        .y_label_area_size(70)
        .build_cartesian_2d(-0.5f64..nx as f64 - 0.5, -0.5f64..ny as f64 - 0.5)
        .map_err(de)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (spaxel)")
        .y_desc("y (spaxel)")
        .label_style(text(14.0))
        .axis_desc_style(text(15.0))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(de)?;
    let cells = (0..nx * ny).filter_map(|i| {
        let (x, y) = ((i % nx) as f64, (i / nx) as f64);
        colour(i).map(|c| Rectangle::new([(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)], c.filled()))
    });
    chart.draw_series(cells).map_err(de)?;
    // Frame on top of the cells.
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(-0.5, -0.5), (nx as f64 - 0.5, ny as f64 - 0.5)],
            BLACK.stroke_width(1),
        )))
        .map_err(de)?;
    match key {
        MapKey::Bar { lo, hi, unit, cmap } => draw_colour_bar(&key_area, *lo, *hi, unit, cmap),
        MapKey::Legend { labels, colours } => draw_square_legend(&key_area, labels, colours),
    }
}

fn draw_colour_bar(
    area: &Area,
    lo: f64,
    hi: f64,
    unit: &str,
    cmap: &dyn Fn(f64) -> RGBColor,
) -> std::result::Result<(), String> {
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo - 0.5, lo + 0.5)
    };
    let mut chart = ChartBuilder::on(area)
        .margin_top(50)
        .margin_bottom(55)
        .margin_right(5)
        .y_label_area_size(70)
        .right_y_label_area_size(0)
        .build_cartesian_2d(0f64..1.0, lo..hi)
        .map_err(de)?;
    let n = 200;
    let step = (hi - lo) / n as f64;
    chart
        .draw_series((0..n).map(|k| {
            let v0 = lo + k as f64 * step;
            Rectangle::new(
                [(0.0, v0), (1.0, v0 + step)],
                cmap((k as f64 + 0.5) / n as f64).filled(),
            )
        }))
        .map_err(de)?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(0.0, lo), (1.0, hi)],
            BLACK.stroke_width(1),
        )))
        .map_err(de)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(unit)
        .label_style(text(13.0))
        .axis_desc_style(text(15.0))
        .y_labels(7)
        .y_label_formatter(&|v| format!("{} ", tick_format(lo, hi)(v)))
        .draw()
        .map_err(de)?;
    Ok(())
}

fn draw_square_legend(
    area: &Area,
    labels: &[String],
    colours: &[RGBColor],
) -> std::result::Result<(), String> {
    let style = text(14.0).pos(Pos::new(HPos::Left, VPos::Center));
    for (i, (l, c)) in labels.iter().zip(colours).enumerate() {
        let y = 70 + 26 * i as i32;
        area.draw(&Rectangle::new([(8, y - 8), (24, y + 8)], c.filled()))
            .map_err(de)?;
        area.draw(&Rectangle::new(
            [(8, y - 8), (24, y + 8)],
            BLACK.stroke_width(1),
        ))
        .map_err(de)?;
        area.draw(&Text::new(l.clone(), (32, y), style.clone()))
            .map_err(de)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_maps_ends_and_middle() {
        assert_eq!(diverging(-1.0), RGBColor(0x05, 0x30, 0x61));
        assert_eq!(diverging(1.0), RGBColor(0x67, 0x00, 0x1f));
        assert_eq!(diverging(0.0), RGBColor(0xf7, 0xf7, 0xf7));
        assert_eq!(sequential(0.0), RGBColor(68, 1, 84));
        assert_eq!(sequential(2.0), RGBColor(253, 231, 37));
        assert_ne!(category_colour(0), category_colour(1));
    }

    #[test]
    fn tick_labels() {
        let f = tick_format(-200.0, 200.0);
        assert_eq!((f(&-150.0), f(&0.0)), ("-150".to_string(), "0".to_string()));
        let f = tick_format(0.0, 1.05);
        assert_eq!((f(&0.2), f(&1.0)), ("0.2".to_string(), "1.0".to_string()));
        let f = tick_format(-0.03, 0.01);
        assert_eq!(
            (f(&-0.0001), f(&-0.02)),
            ("0.000".to_string(), "-0.020".to_string())
        );
    }

    #[test]
    fn legend_avoids_data() {
        let pts: Vec<(f64, f64)> = (0..100).map(|i| (i as f64, i as f64)).collect();
        let pos = legend_corner(&pts, (0.0, 100.0), (0.0, 100.0), 3, (700.0, 450.0));
        // a rising diagonal leaves the upper-left and lower-right corners free
        assert!(matches!(
            pos,
            SeriesLabelPosition::UpperLeft | SeriesLabelPosition::LowerRight
        ));
    }

    #[test]
    fn quantiles_and_ranges() {
        let v = [3.0, f64::NAN, 1.0, 2.0, 4.0];
        assert_eq!(quantile(&v, 0.5), 2.5);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!(quantile(&[f64::NAN], 0.5).is_nan());
        assert_eq!(data_range([&[0.0, 10.0][..]]), (-0.5, 10.5));
        assert_eq!(data_range([&[f64::NAN][..]]), (0.0, 1.0));
    }

    #[test]
    fn font_renders_text() {
        // Text drawn with the bundled font leaves dark pixels on a white canvas.
        ensure_font().unwrap();
        let mut buf = vec![255u8; 200 * 60 * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (200, 60)).into_drawing_area();
            root.draw(&Text::new("km/s 0123", (10, 20), text(24.0)))
                .unwrap();
            root.present().unwrap();
        }
        let dark = buf.chunks(3).filter(|p| p[0] < 128).count();
        assert!(dark > 100, "only {dark} dark pixels: text did not render");
    }
}
