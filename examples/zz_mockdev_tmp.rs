use velmap::mock::{load_mock, simulate};
use velmap::spectrum::snr::der_snr_f32;
fn main() {
    for snr0 in [50.0, 12.3, 4.0] {
        let mut cfg = load_mock("paper-1d").unwrap();
        cfg.snr.snr0 = snr0;
        let mut r = vec![];
        for seed in 0..20 {
            let m = simulate(&cfg, seed, None).unwrap();
            for i in 0..57 { r.push(der_snr_f32(m.cube.flux_of(i), m.cube.good_of(i)).unwrap() / m.truth.snr[i]); }
        }
        let n = r.len() as f64; let mean = r.iter().sum::<f64>()/n;
        let sd = (r.iter().map(|x| (x-mean)*(x-mean)).sum::<f64>()/n).sqrt();
        let mx = r.iter().fold(0.0f64, |a, x| a.max((x-1.0).abs()));
        println!("{snr0}: mean {mean:.4} sd {sd:.4} maxdev {mx:.4}");
    }
}
