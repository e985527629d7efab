//! `pairs.csv`: one row per pair estimate of a local map, so that anyone can recombine or
//! refit them (`velmap fit` reads it back).
//!
//! Columns: `a_x, a_y, b_x, b_y` (zero-based spaxels; the estimate is of v_b − v_a), `kind`
//! (`ref-spaxel`, `ref-anchor`, `anchor-spaxel`, `anchor-candidate`), `a_snr, b_snr`,
//! `dv_kms, sigma_kms` (empty unless fit), `n_bins_pass`, `fit` (0/1), `c_min` (empty if
//! infinite), then for each bin j = 0..n_bins: `bin{j}_lo_aa, bin{j}_hi_aa` (bin limits in
//! b's observed frame, Å), `bin{j}_dv_ab_kms` (estimate of v_b − v_a from smoothing a),
//! `bin{j}_dv_ba_kms` (estimate of v_a − v_b from smoothing b), `bin{j}_edge` (0/1: a
//! correlation peaked at the edge of the search range), `bin{j}_pass` (0/1),
//! `bin{j}_c_min`, `bin{j}_sd_kms` (the bin's Cramér-Rao error, km/s, which sets its weight
//! in the pair's mean with `--bin-weights information`; empty where unknown); last,
//! `dsigma2_kms2, dsigma2_err_kms2` (σ_b² − σ_a² of the LOSVDs from
//! the correlation peaks' widths and its 1σ error, km²/s², empty unless measured;
//! [`crate::xcorr::PairEstimate`]) and `n_bins_width` (the passing bins with peak widths).

use crate::technique::LocalMap;
use std::fmt::Write;

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        String::new()
    }
}

fn opt(v: Option<f64>) -> String {
    v.map(num).unwrap_or_default()
}

/// The CSV text of every pair of `map`.
pub fn pairs_csv(map: &LocalMap) -> String {
    let nb = map.config.pair.n_bins;
    let mut s =
        String::from("a_x,a_y,b_x,b_y,kind,a_snr,b_snr,dv_kms,sigma_kms,n_bins_pass,fit,c_min");
    for j in 0..nb {
        write!(
            s,
            ",bin{j}_lo_aa,bin{j}_hi_aa,bin{j}_dv_ab_kms,bin{j}_dv_ba_kms,bin{j}_edge,bin{j}_pass,bin{j}_c_min,bin{j}_sd_kms"
        )
        .unwrap();
    }
    s.push_str(",dsigma2_kms2,dsigma2_err_kms2,n_bins_width\n");
    for p in &map.pairs {
        let (a, b) = (&map.spaxels[p.a], &map.spaxels[p.b]);
        let e = &p.estimate;
        write!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
            a.x,
            a.y,
            b.x,
            b.y,
            p.kind.name(),
            num(a.snr),
            num(b.snr),
            num(e.dv_kms),
            num(e.sigma_kms),
            e.n_bins_pass,
            e.fit as u8,
            num(e.c_min)
        )
        .unwrap();
        for j in 0..nb {
            match e.bins.get(j) {
                Some(bin) => write!(
                    s,
                    ",{},{},{},{},{},{},{},{}",
                    num(bin.lo_aa),
                    num(bin.hi_aa),
                    opt(bin.dv_ab_kms),
                    opt(bin.dv_ba_kms),
                    (bin.at_edge_ab || bin.at_edge_ba) as u8,
                    bin.pass as u8,
                    num(bin.c_min),
                    num(bin.sd_kms)
                )
                .unwrap(),
                None => s.push_str(",,,,,0,0,,"),
            }
        }
        writeln!(
            s,
            ",{},{},{}",
            num(e.dsigma2_kms2),
            num(e.dsigma2_err_kms2),
            e.n_bins_width
        )
        .unwrap();
    }
    s
}
