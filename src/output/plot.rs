//! Plot primitives shared by the figures: the bundled font, colour maps, the output formats
//! (PNG, SVG, PDF), a sky-map painter with its colour bar or legend, and axis-range helpers.
//!
//! Text uses DejaVu Sans from the `dejavu` crate, registered with plotters' `ab_glyph`
//! font table under the family name [`FONT`] on first use, so no system font is needed.
//! Every figure is drawn on a [`Canvas`], a plotters backend that is the bitmap, the SVG or
//! velmap's own PDF backend ([`super::pdf`]); [`save_figure`] picks it from the file name's
//! extension (`.svg`, `.pdf`, anything else PNG). PNGs are drawn into an RGB buffer and
//! encoded with the `png` crate, so the bytes are deterministic (no time chunk); SVG text
//! names the font family `sans-serif`; PDF text is filled DejaVu outlines.

use crate::error::{Error, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters_backend::{BackendColor, BackendCoord, DrawingErrorKind};
use std::path::Path;
use std::sync::OnceLock;

/// The font family every figure uses (DejaVu Sans, bundled).
pub const FONT: &str = "sans-serif";

/// The file format of the figures (`--figure-format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FigureFormat {
    /// 8-bit RGB PNG (the default).
    #[default]
    Png,
    /// SVG 1.1 (text as `<text>` in the `sans-serif` family).
    Svg,
    /// PDF 1.4, vector, one page (text as filled DejaVu Sans outlines).
    Pdf,
}

impl FigureFormat {
    /// The file-name extension, without the dot.
    pub fn ext(self) -> &'static str {
        match self {
            FigureFormat::Png => "png",
            FigureFormat::Svg => "svg",
            FigureFormat::Pdf => "pdf",
        }
    }
    /// `stem.<ext>`.
    pub fn file(self, stem: &str) -> String {
        format!("{stem}.{}", self.ext())
    }
    /// The format a file name's extension implies (`.svg`, `.pdf`; anything else PNG).
    pub fn of_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("svg") => FigureFormat::Svg,
            Some(e) if e.eq_ignore_ascii_case("pdf") => FigureFormat::Pdf,
            _ => FigureFormat::Png,
        }
    }
}

impl std::fmt::Display for FigureFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.ext())
    }
}

impl std::str::FromStr for FigureFormat {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "png" => Ok(FigureFormat::Png),
            "svg" => Ok(FigureFormat::Svg),
            "pdf" => Ok(FigureFormat::Pdf),
            _ => Err(format!("'{s}' is not a figure format: png, svg or pdf")),
        }
    }
}

/// The error of a [`Canvas`] (the wrapped backend's, as text).
#[derive(Debug)]
pub struct CanvasError(pub String);

impl std::fmt::Display for CanvasError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for CanvasError {}

/// The backend every figure draws on: one of plotters' bitmap and SVG backends or
/// velmap's PDF backend, chosen at run time.
pub enum Canvas<'a> {
    Bitmap(BitMapBackend<'a>),
    Svg(SVGBackend<'a>),
    Pdf(super::pdf::PdfBackend<'a>),
}

fn conv<T, E: std::error::Error + Send + Sync>(
    r: std::result::Result<T, DrawingErrorKind<E>>,
) -> std::result::Result<T, DrawingErrorKind<CanvasError>> {
    r.map_err(|e| match e {
        DrawingErrorKind::DrawingError(e) => {
            DrawingErrorKind::DrawingError(CanvasError(e.to_string()))
        }
        DrawingErrorKind::FontError(f) => DrawingErrorKind::FontError(f),
    })
}

macro_rules! each {
    ($self:ident, $b:ident => $e:expr) => {
        match $self {
            Canvas::Bitmap($b) => conv($e),
            Canvas::Svg($b) => conv($e),
            Canvas::Pdf($b) => conv($e),
        }
    };
}

impl DrawingBackend for Canvas<'_> {
    type ErrorType = CanvasError;
    fn get_size(&self) -> (u32, u32) {
        match self {
            Canvas::Bitmap(b) => b.get_size(),
            Canvas::Svg(b) => b.get_size(),
            Canvas::Pdf(b) => b.get_size(),
        }
    }
    fn ensure_prepared(&mut self) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.ensure_prepared())
    }
    fn present(&mut self) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.present())
    }
    fn draw_pixel(
        &mut self,
        p: BackendCoord,
        c: BackendColor,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.draw_pixel(p, c))
    }
    fn draw_line<S: plotters_backend::BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.draw_line(from, to, style))
    }
    fn draw_rect<S: plotters_backend::BackendStyle>(
        &mut self,
        ul: BackendCoord,
        br: BackendCoord,
        style: &S,
        fill: bool,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.draw_rect(ul, br, style, fill))
    }
    fn draw_path<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.draw_path(path, style))
    }
    fn draw_circle<S: plotters_backend::BackendStyle>(
        &mut self,
        c: BackendCoord,
        r: u32,
        style: &S,
        fill: bool,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.draw_circle(c, r, style, fill))
    }
    fn fill_polygon<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.fill_polygon(vert, style))
    }
    fn draw_text<T: plotters_backend::BackendTextStyle>(
        &mut self,
        text: &str,
        style: &T,
        pos: BackendCoord,
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.draw_text(text, style, pos))
    }
    fn estimate_text_size<T: plotters_backend::BackendTextStyle>(
        &self,
        text: &str,
        style: &T,
    ) -> std::result::Result<(u32, u32), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.estimate_text_size(text, style))
    }
    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> std::result::Result<(), DrawingErrorKind<CanvasError>> {
        each!(self, b => b.blit_bitmap(pos, size, src))
    }
}

/// A drawing area of a figure's [`Canvas`].
pub type Area<'a> = DrawingArea<Canvas<'a>, Shift>;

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

/// Draw with `draw` on a white `w × h` canvas (pixels) and write it to `path` in the
/// format of its extension ([`FigureFormat::of_path`]): PNG (8-bit RGB), SVG or PDF.
pub fn save_figure(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&Area) -> std::result::Result<(), String>,
) -> Result<()> {
    ensure_font()?;
    let oe = |e: &dyn std::fmt::Display| Error::output(path, e.to_string());
    let paint = |canvas: Canvas| -> Result<()> {
        let root = canvas.into_drawing_area();
        root.fill(&WHITE).map_err(|e| oe(&e))?;
        draw(&root).map_err(|e| Error::output(path, format!("drawing failed: {e}")))?;
        root.present().map_err(|e| oe(&e))
    };
    match FigureFormat::of_path(path) {
        FigureFormat::Png => {
            let mut buf = vec![255u8; w as usize * h as usize * 3];
            paint(Canvas::Bitmap(BitMapBackend::with_buffer(&mut buf, (w, h))))?;
            let file = std::fs::File::create(path).map_err(|e| oe(&e))?;
            let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc.write_header().map_err(|e| oe(&e))?;
            wr.write_image_data(&buf).map_err(|e| oe(&e))?;
            wr.finish().map_err(|e| oe(&e))
        }
        FigureFormat::Svg => {
            let mut s = String::new();
            paint(Canvas::Svg(SVGBackend::with_string(&mut s, (w, h))))?;
            std::fs::write(path, s).map_err(|e| oe(&e))
        }
        FigureFormat::Pdf => {
            let mut b = Vec::new();
            paint(Canvas::Pdf(super::pdf::PdfBackend::new(&mut b, (w, h))))?;
            std::fs::write(path, b).map_err(|e| oe(&e))
        }
    }
}

/// Turn any drawing error into the `String` [`save_figure`]'s closure returns.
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

/// Margins of a map figure around the sky panel, pixels: title band, left (tick labels
/// and axis description), right gap, bottom (tick labels and axis description).
const MAP_TOP: u32 = 60;
const MAP_LEFT: u32 = 92;
const MAP_RIGHT: u32 = 15;
const MAP_BOTTOM: u32 = 60;

/// The sky panel of a map figure: its data ranges (x = −ΔRA so that east is left, y = ΔDec,
/// arcsec) and its size in pixels (same scale on both axes, about 600 pixels on the longer).
pub fn sky_panel(frame: &super::sky::MapFrame) -> ((f64, f64), (f64, f64), (u32, u32)) {
    let (e0, e1, n0, n1) = frame.extent();
    let pad = 0.02 * (e1 - e0).max(n1 - n0);
    let (u0, u1) = (-e1 - pad, -e0 + pad);
    let (v0, v1) = (n0 - pad, n1 + pad);
    let scale = 600.0 / (u1 - u0).max(v1 - v0);
    let scale = scale.min(40.0 / frame.spaxel_arcsec());
    let w = ((u1 - u0) * scale).round().max(60.0) as u32;
    let h = ((v1 - v0) * scale).round().max(60.0) as u32;
    ((u0, u1), (v0, v1), (w, h))
}

/// The figure size for a map in `frame` with a key `key_width` pixels wide, and the pixel
/// position of the sky panel's upper-left corner.
pub fn map_layout(frame: &super::sky::MapFrame, key_width: u32) -> ((u32, u32), (u32, u32)) {
    let (_, _, (w, h)) = sky_panel(frame);
    (
        (
            6 + MAP_LEFT + w + MAP_RIGHT + key_width,
            MAP_TOP + h + MAP_BOTTOM,
        ),
        (6 + MAP_LEFT, MAP_TOP),
    )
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

/// Paint a spaxel map on the sky: each spaxel `i = y*nx + x` of `frame`'s grid is the
/// quadrilateral its WCS maps it to, coloured `colour(i)` (`None` = blank), with ΔRA (east
/// to the left) and ΔDec axes in arcsec from the frame's origin, the reference spaxel
/// marked with a cross, a compass (N and E arrows, and the directions of the cube's +x and
/// +y pixel axes from the WCS matrix) in the upper right, the PSF's FWHM as a circle in the
/// lower left, the title and the key (colour bar with its unit, or legend).
pub fn draw_map(
    root: &Area,
    frame: &super::sky::MapFrame,
    colour: &dyn Fn(usize) -> Option<RGBColor>,
    title: &str,
    key: &MapKey,
) -> std::result::Result<(), String> {
    let kw = key_width(key);
    let (w, _) = root.dim_in_pixel();
    let (map_area, key_area) = root.split_horizontally(w - kw);
    let (title_area, map_area) = map_area.split_vertically(MAP_TOP - 10);
    title_area
        .draw(&Text::new(
            title.to_string(),
            ((w - kw) as i32 / 2, 16),
            text(20.0).pos(Pos::new(HPos::Center, VPos::Top)),
        ))
        .map_err(de)?;
    let ((u0, u1), (v0, v1), _) = sky_panel(frame);
    let mut chart = ChartBuilder::on(&map_area)
        .margin_top(10)
        .margin_left(6)
        .margin_right(MAP_RIGHT)
        .x_label_area_size(MAP_BOTTOM)
        .y_label_area_size(MAP_LEFT)
        .build_cartesian_2d(u0..u1, v0..v1)
        .map_err(de)?;
    let (xl, yl) = frame.axis_labels();
    let xfmt = tick_format(u0, u1);
    let yfmt = tick_format(v0, v1);
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(xl)
        .y_desc(yl)
        .label_style(text(14.0))
        .axis_desc_style(text(15.0))
        .x_label_formatter(&|v| xfmt(&-v))
        .y_label_formatter(&|v| yfmt(v))
        .draw()
        .map_err(de)?;
    let (nx, ny) = (frame.nx, frame.ny);
    let sky = |(e, n): (f64, f64)| (-e, n);
    let cells = (0..nx * ny).filter_map(|i| {
        colour(i).map(|c| {
            let pts: Vec<(f64, f64)> = frame
                .spaxel_corners(i % nx, i / nx)
                .into_iter()
                .map(sky)
                .collect();
            Polygon::new(pts, c.filled())
        })
    });
    chart.draw_series(cells).map_err(de)?;
    // Outline of the cube's grid on top of the cells.
    let xm = nx.max(1) as f64 - 0.5;
    let ym = ny.max(1) as f64 - 0.5;
    let outline: Vec<(f64, f64)> = [(-0.5, -0.5), (xm, -0.5), (xm, ym), (-0.5, ym), (-0.5, -0.5)]
        .into_iter()
        .map(|(x, y)| sky(frame.offset(x, y)))
        .collect();
    chart
        .draw_series(std::iter::once(PathElement::new(
            outline,
            BLACK.mix(0.6).stroke_width(1),
        )))
        .map_err(de)?;
    let (pw, _) = chart.plotting_area().dim_in_pixel();
    let px_per_arcsec = pw as f64 / (u1 - u0);
    // The reference spaxel: a black cross with a white halo.
    if let Some((rx, ry)) = frame.reference {
        let at = sky(frame.offset(rx as f64, ry as f64));
        for (c, wdt, len) in [(WHITE, 5, 10), (BLACK, 2, 9)] {
            let cross = EmptyElement::at(at)
                + PathElement::new(vec![(-len, 0), (len, 0)], c.stroke_width(wdt))
                + PathElement::new(vec![(0, -len), (0, len)], c.stroke_width(wdt));
            chart.draw_series(std::iter::once(cross)).map_err(de)?;
        }
    }
    // Compass in the upper right: N and E on the sky, and the cube's +x and +y axes.
    let arm = 38.0f64;
    let corner = (
        u1 - (arm + 28.0) / px_per_arcsec,
        v1 - (arm + 26.0) / px_per_arcsec,
    );
    let dir_px = |pa_deg: f64| {
        // a sky direction at PA (east of north) on the panel: east left, north up
        let t = pa_deg.to_radians();
        (-t.sin(), -t.cos()) // backend y grows downwards
    };
    let (pax, pay) = frame.pixel_axes_pa();
    // The pixel axes only when the grid is not north-up, east-left (they would hide N, E).
    let off = |a: f64, b: f64| ((a - b + 540.0).rem_euclid(360.0) - 180.0).abs() > 0.5;
    let grey = RGBColor(110, 110, 110);
    let mut arrows = vec![(0.0, "N", BLACK, 2), (90.0, "E", BLACK, 2)];
    if off(pax, 270.0) || off(pay, 0.0) {
        arrows.insert(0, (pay, "+y", grey, 1));
        arrows.insert(0, (pax, "+x", grey, 1));
    }
    for (pa, label, c, wdt) in arrows {
        let (dx, dy) = dir_px(pa);
        let len = if wdt == 2 { arm } else { 0.7 * arm };
        let tip = ((dx * len).round() as i32, (dy * len).round() as i32);
        // arrow head: two short strokes back from the tip at ±25°
        let head = |s: f64| {
            let (c25, s25) = (25f64.to_radians().cos(), s * 25f64.to_radians().sin());
            let (bx, by) = (-dx * c25 + dy * s25, -dy * c25 - dx * s25);
            (
                tip.0 + (bx * 9.0).round() as i32,
                tip.1 + (by * 9.0).round() as i32,
            )
        };
        let lab = (
            (dx * (len + 11.0)).round() as i32,
            (dy * (len + 11.0)).round() as i32,
        );
        let size = if wdt == 2 { 15.0 } else { 12.0 };
        let e = EmptyElement::at(corner)
            + PathElement::new(vec![(0, 0), tip], c.stroke_width(wdt))
            + PathElement::new(vec![head(1.0), tip, head(-1.0)], c.stroke_width(wdt))
            + Text::new(
                label.to_string(),
                lab,
                text(size)
                    .color(&c)
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            );
        chart.draw_series(std::iter::once(e)).map_err(de)?;
    }
    // The PSF in the lower left: a circle of diameter FWHM.
    if let Some(psf) = &frame.psf {
        let r_px = (0.5 * psf.fwhm_arcsec * px_per_arcsec).round().max(2.0);
        let r = r_px / px_per_arcsec;
        let pad = 10.0 / px_per_arcsec;
        let at = (u0 + pad + r, v0 + pad + r);
        let label = if psf.source == "assumed" {
            format!("PSF {:.1}″ FWHM (assumed)", psf.fwhm_arcsec)
        } else {
            format!("PSF {:.2}″ FWHM ({})", psf.fwhm_arcsec, psf.source)
        };
        let e = EmptyElement::at(at)
            + Circle::new(
                (0, 0),
                r_px as i32,
                RGBColor(120, 120, 120).mix(0.35).filled(),
            )
            + Circle::new((0, 0), r_px as i32, BLACK.stroke_width(1))
            + Text::new(
                label,
                (r_px as i32 + 6, 0),
                text(12.0).pos(Pos::new(HPos::Left, VPos::Center)),
            );
        chart.draw_series(std::iter::once(e)).map_err(de)?;
    }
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
        .margin_top(MAP_TOP)
        .margin_bottom(MAP_BOTTOM)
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
        let y = MAP_TOP as i32 + 20 + 26 * i as i32;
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
            let root =
                Canvas::Bitmap(BitMapBackend::with_buffer(&mut buf, (200, 60))).into_drawing_area();
            root.draw(&Text::new("km/s 0123", (10, 20), text(24.0)))
                .unwrap();
            root.present().unwrap();
        }
        let dark = buf.chunks(3).filter(|p| p[0] < 128).count();
        assert!(dark > 100, "only {dark} dark pixels: text did not render");
    }
}
