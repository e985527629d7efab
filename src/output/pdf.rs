//! A small vector PDF drawing backend for plotters, so that every figure can be written as
//! PDF for a journal without a system library or an SVG converter.
//!
//! One page of `w × h` figure pixels at 0.75 pt per pixel (96 pixels per inch, the scale the
//! SVG backend implies). Lines, rectangles, polygons and circles become PDF path operators;
//! translucent colours use an `ExtGState` per opacity. Text is drawn as filled glyph
//! outlines of the bundled DejaVu Sans (read with `ab_glyph`), laid out as the bitmap backend
//! lays it out (same advances and kerning, baseline half the font size below the top of the
//! text box), so no font is embedded and any glyph DejaVu has (σ, Δ, ≤, ″, …) prints. The
//! content stream is Flate-compressed; the output is deterministic (no date, no ID).

use ab_glyph::{Font, FontRef, OutlineCurve, ScaleFont};
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingBackend, DrawingErrorKind,
    FontStyle, FontTransform,
};
use std::fmt::Write as _;
use std::io::Write as _;

/// PDF points per figure pixel.
pub const PT_PER_PX: f64 = 0.75;

/// The error of [`PdfBackend`] (it only fails on text layout).
#[derive(Debug)]
pub struct PdfError(pub String);

impl std::fmt::Display for PdfError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for PdfError {}

/// A plotters backend that writes a one-page PDF into `out` when presented.
pub struct PdfBackend<'a> {
    size: (u32, u32),
    ops: String,
    /// Opacities used, in first-use order (`/G<k>` is `alphas[k]`).
    alphas: Vec<u16>,
    out: &'a mut Vec<u8>,
}

impl<'a> PdfBackend<'a> {
    /// A blank `w × h` pixel page that [`DrawingBackend::present`] writes into `out`.
    pub fn new(out: &'a mut Vec<u8>, size: (u32, u32)) -> Self {
        Self {
            size,
            ops: String::new(),
            alphas: Vec::new(),
            out,
        }
    }

    /// Set fill (`fill`) or stroke colour and opacity; `None` if fully transparent.
    fn colour(&mut self, c: BackendColor, fill: bool) -> Option<()> {
        if c.alpha <= 0.0 {
            return None;
        }
        let (r, g, b) = c.rgb;
        let op = if fill { "rg" } else { "RG" };
        let _ = writeln!(
            self.ops,
            "{} {} {} {op}",
            num(r as f64 / 255.0),
            num(g as f64 / 255.0),
            num(b as f64 / 255.0)
        );
        let a = (c.alpha.clamp(0.0, 1.0) * 1000.0).round() as u16;
        let k = match self.alphas.iter().position(|&x| x == a) {
            Some(k) => k,
            None => {
                self.alphas.push(a);
                self.alphas.len() - 1
            }
        };
        let _ = writeln!(self.ops, "/G{k} gs");
        Some(())
    }

    /// Page coordinates (PDF y up) of the pixel position `(x, y)` (y down).
    fn pt(&self, x: f64, y: f64) -> String {
        format!("{} {}", num(x), num(self.size.1 as f64 - y))
    }

    fn poly_path(&mut self, pts: &[(f64, f64)], close: bool) {
        for (i, &(x, y)) in pts.iter().enumerate() {
            let p = self.pt(x, y);
            let _ = writeln!(self.ops, "{p} {}", if i == 0 { "m" } else { "l" });
        }
        if close {
            self.ops.push_str("h\n");
        }
    }

    /// The finished PDF file.
    fn document(&self) -> Vec<u8> {
        let (w, h) = (
            self.size.0 as f64 * PT_PER_PX,
            self.size.1 as f64 * PT_PER_PX,
        );
        let content = format!(
            "q\n{} 0 0 {} 0 0 cm\n{}Q\n",
            num(PT_PER_PX),
            num(PT_PER_PX),
            self.ops
        );
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(content.as_bytes()).expect("writing to memory");
        let stream = z.finish().expect("writing to memory");
        let mut gs = String::new();
        for (k, a) in self.alphas.iter().enumerate() {
            let a = num(*a as f64 / 1000.0);
            let _ = write!(gs, "/G{k} << /Type /ExtGState /ca {a} /CA {a} >> ");
        }
        let objects: Vec<Vec<u8>> = vec![
            b"<< /Type /Catalog /Pages 2 0 R >>".to_vec(),
            b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>".to_vec(),
            format!(
                "<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {} {}] /Resources << /ExtGState << {gs}>> >> /Contents 4 0 R >>",
                num(w),
                num(h)
            )
            .into_bytes(),
            {
                let mut s =
                    format!("<< /Length {} /Filter /FlateDecode >>\nstream\n", stream.len())
                        .into_bytes();
                s.extend_from_slice(&stream);
                s.extend_from_slice(b"\nendstream");
                s
            },
            b"<< /Producer (velmap) >>".to_vec(),
        ];
        let mut doc = b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n".to_vec();
        let mut offsets = Vec::new();
        for (k, o) in objects.iter().enumerate() {
            offsets.push(doc.len());
            doc.extend_from_slice(format!("{} 0 obj\n", k + 1).as_bytes());
            doc.extend_from_slice(o);
            doc.extend_from_slice(b"\nendobj\n");
        }
        let xref = doc.len();
        let mut t = format!("xref\n0 {}\n0000000000 65535 f \n", objects.len() + 1);
        for o in offsets {
            let _ = write!(t, "{o:010} 00000 n \n");
        }
        let _ = write!(
            t,
            "trailer\n<< /Size {} /Root 1 0 R /Info 5 0 R >>\nstartxref\n{xref}\n%%EOF\n",
            objects.len() + 1
        );
        doc.extend_from_slice(t.as_bytes());
        doc
    }
}

/// A number for a PDF content stream: at most 3 decimals, no exponent, no "-0".
fn num(v: f64) -> String {
    let s = format!("{:.3}", if v.is_finite() { v } else { 0.0 });
    let s = s.trim_end_matches('0').trim_end_matches('.');
    match s {
        "-0" | "" => "0".to_string(),
        s => s.to_string(),
    }
}

/// The bundled DejaVu face for a plotters font style.
fn face(style: FontStyle) -> Option<FontRef<'static>> {
    let bytes = match style {
        FontStyle::Bold => dejavu::sans::bold(),
        FontStyle::Oblique | FontStyle::Italic => dejavu::sans::oblique(),
        FontStyle::Normal => dejavu::sans::regular(),
    };
    FontRef::try_from_slice(bytes).ok()
}

impl DrawingBackend for PdfBackend<'_> {
    type ErrorType = PdfError;

    fn get_size(&self) -> (u32, u32) {
        self.size
    }
    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<PdfError>> {
        Ok(())
    }
    fn present(&mut self) -> Result<(), DrawingErrorKind<PdfError>> {
        *self.out = self.document();
        Ok(())
    }
    fn draw_pixel(
        &mut self,
        (x, y): BackendCoord,
        c: BackendColor,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        if self.colour(c, true).is_some() {
            let p = self.pt(x as f64, y as f64 + 1.0);
            let _ = writeln!(self.ops, "{p} 1 1 re f");
        }
        Ok(())
    }
    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        self.draw_path([from, to], style)
    }
    fn draw_rect<S: BackendStyle>(
        &mut self,
        ul: BackendCoord,
        br: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        if self.colour(style.color(), fill).is_none() {
            return Ok(());
        }
        let (x0, y0) = (ul.0.min(br.0) as f64, ul.1.min(br.1) as f64);
        let (x1, y1) = (ul.0.max(br.0) as f64, ul.1.max(br.1) as f64);
        if fill {
            // Pixel rectangles include both corners, as the bitmap backend fills them.
            let p = self.pt(x0, y1 + 1.0);
            let _ = writeln!(
                self.ops,
                "{p} {} {} re f",
                num(x1 - x0 + 1.0),
                num(y1 - y0 + 1.0)
            );
        } else {
            let _ = writeln!(self.ops, "{} w", num(style.stroke_width() as f64));
            let p = self.pt(x0, y1);
            let _ = writeln!(self.ops, "{p} {} {} re S", num(x1 - x0), num(y1 - y0));
        }
        Ok(())
    }
    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        if self.colour(style.color(), false).is_none() {
            return Ok(());
        }
        let pts: Vec<(f64, f64)> = path
            .into_iter()
            .map(|(x, y)| (x as f64, y as f64))
            .collect();
        if pts.len() < 2 {
            return Ok(());
        }
        let _ = writeln!(self.ops, "{} w 1 J 1 j", num(style.stroke_width() as f64));
        self.poly_path(&pts, false);
        self.ops.push_str("S\n");
        Ok(())
    }
    fn draw_circle<S: BackendStyle>(
        &mut self,
        (cx, cy): BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        if self.colour(style.color(), fill).is_none() {
            return Ok(());
        }
        let (cx, cy, r) = (cx as f64, cy as f64, radius as f64);
        // Four cubic arcs, control distance 4/3 (√2 − 1) r.
        let k = 0.552_284_749_8 * r;
        let _ = writeln!(self.ops, "{} m", self.pt(cx + r, cy));
        for (c1, c2, e) in [
            ((cx + r, cy - k), (cx + k, cy - r), (cx, cy - r)),
            ((cx - k, cy - r), (cx - r, cy - k), (cx - r, cy)),
            ((cx - r, cy + k), (cx - k, cy + r), (cx, cy + r)),
            ((cx + k, cy + r), (cx + r, cy + k), (cx + r, cy)),
        ] {
            let s = format!(
                "{} {} {} c",
                self.pt(c1.0, c1.1),
                self.pt(c2.0, c2.1),
                self.pt(e.0, e.1)
            );
            self.ops.push_str(&s);
            self.ops.push('\n');
        }
        if fill {
            self.ops.push_str("f\n");
        } else {
            let _ = writeln!(self.ops, "{} w h S", num(style.stroke_width() as f64));
        }
        Ok(())
    }
    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        if self.colour(style.color(), true).is_none() {
            return Ok(());
        }
        let pts: Vec<(f64, f64)> = vert
            .into_iter()
            .map(|(x, y)| (x as f64, y as f64))
            .collect();
        if pts.len() < 3 {
            return Ok(());
        }
        self.poly_path(&pts, true);
        self.ops.push_str("f\n");
        Ok(())
    }
    fn draw_text<T: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &T,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<PdfError>> {
        if self.colour(style.color(), true).is_none() {
            return Ok(());
        }
        let font = face(style.style())
            .ok_or_else(|| DrawingErrorKind::DrawingError(PdfError("bundled font".into())))?;
        let size = style.size();
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (bw, bh) = ((max_x - min_x) as f64, (max_y - min_y) as f64);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0.0,
            HPos::Right => -bw,
            HPos::Center => -bw / 2.0,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0.0,
            VPos::Center => -bh / 2.0,
            VPos::Bottom => -bh,
        };
        let tf = style.transform();
        let place = |x: f64, y: f64| -> (f64, f64) {
            let (x, y) = match tf {
                FontTransform::None => (x, y),
                FontTransform::Rotate90 => (-y, x),
                FontTransform::Rotate180 => (-x, -y),
                FontTransform::Rotate270 => (y, -x),
            };
            (pos.0 as f64 + x, pos.1 as f64 + y)
        };
        let sf = font.as_scaled(size as f32);
        let (hs, vs) = (sf.h_scale_factor() as f64, sf.v_scale_factor() as f64);
        let mut pen = 0.0f64;
        let mut prev = None;
        let mut path = String::new();
        for ch in text.chars() {
            let id = sf.glyph_id(ch);
            if let Some(p) = prev {
                pen += sf.kern(p, id) as f64;
            }
            prev = Some(id);
            if let Some(outline) = font.outline(id) {
                // Glyph units (y up from the baseline) to page points.
                let to = |p: ab_glyph::Point| -> String {
                    let (x, y) = place(
                        dx + pen + p.x as f64 * hs,
                        dy + size / 2.0 - p.y as f64 * vs,
                    );
                    self.pt(x, y)
                };
                let mut last: Option<ab_glyph::Point> = None;
                for c in &outline.curves {
                    let (start, end) = match c {
                        OutlineCurve::Line(a, b) => (*a, *b),
                        OutlineCurve::Quad(a, _, b) => (*a, *b),
                        OutlineCurve::Cubic(a, _, _, b) => (*a, *b),
                    };
                    if last.is_none_or(|l| (l.x - start.x).abs() + (l.y - start.y).abs() > 1e-3) {
                        if last.is_some() {
                            path.push_str("h\n");
                        }
                        let _ = writeln!(path, "{} m", to(start));
                    }
                    match c {
                        OutlineCurve::Line(_, b) => {
                            let _ = writeln!(path, "{} l", to(*b));
                        }
                        OutlineCurve::Quad(a, q, b) => {
                            let c1 = ab_glyph::point(
                                a.x + 2.0 / 3.0 * (q.x - a.x),
                                a.y + 2.0 / 3.0 * (q.y - a.y),
                            );
                            let c2 = ab_glyph::point(
                                b.x + 2.0 / 3.0 * (q.x - b.x),
                                b.y + 2.0 / 3.0 * (q.y - b.y),
                            );
                            let _ = writeln!(path, "{} {} {} c", to(c1), to(c2), to(*b));
                        }
                        OutlineCurve::Cubic(_, c1, c2, b) => {
                            let _ = writeln!(path, "{} {} {} c", to(*c1), to(*c2), to(*b));
                        }
                    }
                    last = Some(end);
                }
                if last.is_some() {
                    path.push_str("h\n");
                }
            }
            pen += sf.h_advance(id) as f64;
        }
        if !path.is_empty() {
            self.ops.push_str(&path);
            self.ops.push_str("f\n");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::{num, PdfBackend};
    use plotters::prelude::*;

    #[test]
    fn numbers() {
        assert_eq!(num(1.0), "1");
        assert_eq!(num(-0.0001), "0");
        assert_eq!(num(0.25), "0.25");
        assert_eq!(num(-12.3456), "-12.346");
    }

    #[test]
    fn page_with_shapes_and_text() {
        crate::output::plot::ensure_font().unwrap();
        let mut out = Vec::new();
        {
            let root = PdfBackend::new(&mut out, (200, 100)).into_drawing_area();
            root.fill(&WHITE).unwrap();
            root.draw(&Circle::new((50, 50), 20, RED.mix(0.5).filled()))
                .unwrap();
            root.draw(&PathElement::new(
                vec![(0, 0), (200, 100)],
                BLUE.stroke_width(2),
            ))
            .unwrap();
            root.draw(&Text::new(
                "σ ≤ 5″ km/s",
                (10, 10),
                crate::output::plot::text(14.0),
            ))
            .unwrap();
            root.present().unwrap();
        }
        assert!(out.starts_with(b"%PDF-1.4"));
        assert!(out.ends_with(b"%%EOF\n"));
        let find = |pat: &[u8]| out.windows(pat.len()).rposition(|w| w == pat);
        assert!(find(b"/MediaBox [0 0 150 75]").is_some());
        assert!(find(b"/ca 0.5").is_some());
        // startxref points at the xref table
        let sx = find(b"startxref\n").unwrap() + 10;
        let line: Vec<u8> = out[sx..]
            .iter()
            .take_while(|&&b| b != b'\n')
            .copied()
            .collect();
        let at: usize = String::from_utf8(line).unwrap().parse().unwrap();
        assert!(out[at..].starts_with(b"xref"));
        // and each object offset at its "n 0 obj"
        let t = String::from_utf8_lossy(&out[at..]).to_string();
        for (k, l) in t.lines().skip(3).take(5).enumerate() {
            let off: usize = l[..10].parse().unwrap();
            assert!(out[off..].starts_with(format!("{} 0 obj", k + 1).as_bytes()));
        }
    }
}
