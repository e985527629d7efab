use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::xcorr::{estimate_pair, prepare, PairConfig};
fn main() {
    let a = velmap::cube::read("tests/data/spaxel-38-38.txt".as_ref()).unwrap().spectrum(0);
    let b = velmap::cube::read("tests/data/spaxel-38-26.txt".as_ref()).unwrap().spectrum(0);
    let z: f64 = 0.0282;
    for (lab, sc) in [("iter", SmoothConfig::default()), ("spline", SmoothConfig{kind: SmoothingKind::Spline, ..Default::default()})] {
    for (nad, tell, maxw) in [(false, false, 1e5), (true, false, 1e5), (true, true, 1e5), (true, false, 7400.0), (true, false, 7700.0), (true, true, 7700.0), (true, false, 9000.0)] {
        let mut m = LineMask::with_config(z, &LineMaskConfig { telluric: tell, ..Default::default() });
        let mut iv = m.intervals_aa.clone(); iv.push((maxw, 1e6));
        if nad { for l in [5891.583, 5897.558] { let c = l * (1.0 + z); iv.push((c * (1.0 - 450.0/299792.458), c * (1.0 + 450.0/299792.458))); } }
        m = LineMask::from_intervals(iv);
        let pa = prepare(&a, &sc, &m).unwrap();
        let pb = prepare(&b, &sc, &m).unwrap();
        let e = estimate_pair(&pa, &pb, &PairConfig::default());
        let v: Vec<String> = e.bins.iter().map(|b| format!("{:.0}-{:.0}:{:.0}/{:.0}{}", b.lo_aa, b.hi_aa, b.dv_ab_kms.unwrap_or(f64::NAN), -b.dv_ba_kms.unwrap_or(f64::NAN), if b.pass {""} else {"x"})).collect();
        println!("{lab} nad {nad} tell {tell} max {maxw}: {:.1} ± {:.1} ({}) {}", e.dv_kms, e.sigma_kms, e.n_bins_pass, v.join(" "));
    }}
}
