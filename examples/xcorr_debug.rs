use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::xcorr::{estimate_pair, prepare, PairConfig};
fn main() {
    let a = velmap::cube::read("tests/data/spaxel-38-38.txt".as_ref()).unwrap().spectrum(0);
    let b = velmap::cube::read("tests/data/spaxel-38-26.txt".as_ref()).unwrap().spectrum(0);
    let sc = SmoothConfig::default();
    let m = LineMask::with_config(0.0282, &LineMaskConfig::default());
    let pa = prepare(&a, &sc, &m).unwrap();
    let pb = prepare(&b, &sc, &m).unwrap();
    let mut lo = 3650.0;
    while lo < 10000.0 {
        let hi = lo * 1.06;
        let pc = PairConfig { n_bins: 1, min_bins_pass: 1, bin_edges_aa: Some(vec![lo, hi]), min_pixels: 30, ..Default::default() };
        let e = estimate_pair(&pa, &pb, &pc);
        let bb = &e.bins[0];
        let nu = pb.wave_aa.iter().zip(&pb.usable).filter(|(w, u)| **u && **w >= lo && **w < hi).count();
        println!("{lo:6.0}-{hi:6.0} ({nu:3} px): {:7.1} {:7.1}", bb.dv_ab_kms.unwrap_or(f64::NAN), -bb.dv_ba_kms.unwrap_or(f64::NAN));
        lo = hi;
    }
}
