//! Helpers shared by the I/O tests: building FITS files HDU by HDU.
#![allow(dead_code)]
use std::path::Path;
use velmap::fits::{Bitpix, Card, FitsWriter, Value};

pub mod mocks;
pub mod spectra;

pub enum Data {
    None,
    F32(Vec<f32>),
    F64(Vec<f64>),
    I32(Vec<i32>),
}

pub struct H {
    pub bitpix: Bitpix,
    pub naxes: Vec<usize>,
    pub cards: Vec<Card>,
    pub data: Data,
}

pub fn card(k: &str, v: Value) -> Card {
    Card::new(k, v, "")
}
pub fn s(k: &str, v: &str) -> Card {
    card(k, Value::Str(v.into()))
}
pub fn f(k: &str, v: f64) -> Card {
    card(k, Value::Float(v))
}

pub fn image(name: &str, naxes: &[usize], data: Data, mut cards: Vec<Card>) -> H {
    let bitpix = match &data {
        Data::I32(_) => Bitpix::I32,
        Data::F64(_) => Bitpix::F64,
        _ => Bitpix::F32,
    };
    cards.insert(0, s("EXTNAME", name));
    H {
        bitpix,
        naxes: naxes.to_vec(),
        cards,
        data,
    }
}

pub fn primary(cards: Vec<Card>) -> H {
    H {
        bitpix: Bitpix::F32,
        naxes: vec![],
        cards,
        data: Data::None,
    }
}

/// Bytes of a FITS file made of `hdus` (the first is the primary).
pub fn fits_bytes(hdus: &[H]) -> Vec<u8> {
    let mut w = FitsWriter::new(Vec::new());
    for h in hdus {
        w.begin_image(h.bitpix, &h.naxes, &h.cards).unwrap();
        match &h.data {
            Data::None => {}
            Data::F32(v) => w.write_f32(v).unwrap(),
            Data::F64(v) => w.write_f64(v).unwrap(),
            Data::I32(v) => w.write_i32(v).unwrap(),
        }
    }
    w.finish().unwrap()
}

pub fn write_fits(path: &Path, hdus: &[H]) {
    std::fs::write(path, fits_bytes(hdus)).unwrap();
}

pub fn gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// A small valid MaNGA-layout cube (nx × ny × nw) as HDUs, FITS order (x fastest, then y,
/// then wavelength); flux = 10 + x + 100 y + 0.001 k plus a ripple so DER_SNR is defined.
pub fn manga_hdus(nx: usize, ny: usize, nw: usize) -> Vec<H> {
    let n = nx * ny * nw;
    let mut flux = vec![0f32; n];
    for k in 0..nw {
        for y in 0..ny {
            for x in 0..nx {
                flux[(k * ny + y) * nx + x] = 10.0
                    + x as f32
                    + 100.0 * y as f32
                    + 0.001 * k as f32
                    + if k % 3 == 0 { 0.05 } else { 0.0 };
            }
        }
    }
    let wave: Vec<f64> = (0..nw)
        .map(|k| 3621.596 * 10f64.powf(1e-4 * k as f64))
        .collect();
    vec![
        primary(vec![
            s("PLATEIFU", "1-2"),
            f("OBJRA", 10.0),
            f("OBJDEC", -5.0),
        ]),
        image(
            "FLUX",
            &[nx, ny, nw],
            Data::F32(flux),
            vec![s("BUNIT", "1E-17 erg/s/cm^2/Ang/spaxel")],
        ),
        image("IVAR", &[nx, ny, nw], Data::F32(vec![4.0; n]), vec![]),
        image("MASK", &[nx, ny, nw], Data::I32(vec![0; n]), vec![]),
        image("WAVE", &[nw], Data::F64(wave), vec![]),
    ]
}
