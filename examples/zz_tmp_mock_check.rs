use velmap::mock::{load_mock, MockModel};
use velmap::spectrum::snr::der_snr;
fn main() {
    let mut cfg = load_mock("paper-1d").unwrap();
    cfg.snr.snr0 = 12.3;
    let m = MockModel::new(&cfg, None).unwrap();
    let n = m.geometry.len();
    let nl: Vec<_> = (0..n).map(|i| m.noiseless(i)).collect();
    let sig: Vec<f64> = (0..n).map(|i| m.noise_sigma(&nl[i].0, &nl[i].1, m.geometry[i].snr_target).unwrap()).collect();
    let mut meds = vec![]; let mut r14 = vec![];
    for seed in 0..40 {
        let mut s: Vec<f64> = (0..n).map(|i| { let sp = m.realise_spaxel(i, seed, &nl[i], sig[i]); der_snr(&sp.flux, &sp.good).unwrap() }).collect();
        r14.push(s[14] / m.geometry[14].snr_target);
        s.sort_by(f64::total_cmp); meds.push(s[28]);
    }
    println!("mean median {:.4} target {:.4}; mean ratio at r=-14 {:.4}", meds.iter().sum::<f64>()/40.0, 12.3*(-14.0f64/25.0).exp(), r14.iter().sum::<f64>()/40.0);
}
