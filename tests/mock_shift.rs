//! Templates are shifted accurately (band-limited upsampling + cubic spline, never linear
//! interpolation): a noiseless mock of an analytic template (lines of sigma ≈ 1.3 pixels, well
//! sampled) matches the analytic spectrum to 2e-4 of the continuum and recovers the injected
//! velocities, both signs, to 0.002 km/s (a pixel is 69 km/s). (With a plain cubic spline
//! through the pixels the same test gives errors of 0.09 km/s.)

use velmap::cube::Spectrum;
use velmap::mock::{load_mock, MockModel};
use velmap::templates::Template;

const C: f64 = 299_792.458;
/// Absorption lines: (rest wavelength Å, depth, Gaussian sigma in km/s ≈ 1.3 log pixels).
const LINES: [(f64, f64, f64); 8] = [
    (3934.8, 0.5, 90.0),
    (3969.6, 0.45, 90.0),
    (4305.0, 0.3, 110.0),
    (4862.7, 0.25, 85.0),
    (5176.7, 0.35, 95.0),
    (5895.6, 0.3, 90.0),
    (6564.6, 0.2, 85.0),
    (8544.4, 0.25, 100.0),
];

fn analytic(lambda_rest: f64) -> f64 {
    let cont = 1.0 + 0.2 * ((lambda_rest - 6000.0) / 3000.0);
    let mut f = cont;
    for (l0, d, s_kms) in LINES {
        let s = l0 * s_kms / C;
        f -= cont * d * (-0.5 * ((lambda_rest - l0) / s).powi(2)).exp();
    }
    f
}

fn synthetic_template() -> Template {
    // The MaStar SSP grid: 4541 pixels, log10 step 1e-4 from 10^3.5595 Å.
    let wave: Vec<f64> = (0..4541)
        .map(|i| 10f64.powf(3.5595 + 1e-4 * i as f64))
        .collect();
    let flux: Vec<f64> = wave.iter().map(|&w| analytic(w)).collect();
    let n = wave.len();
    let spec = Spectrum {
        wave_aa: wave,
        flux,
        ivar: vec![1.0; n],
        good: vec![true; n],
    };
    Template::from_spectrum("analytic", &spec, 0.0, None).unwrap()
}

#[test]
fn noiseless_shifted_mock_recovers_the_injected_velocity() {
    let cfg = load_mock("paper-1d").unwrap();
    let tpl = synthetic_template();
    let model = MockModel::new(&cfg, Some(&tpl)).unwrap();
    let z1 = 1.0 + cfg.redshift;
    // The template's normalisation (median of the analytic spectrum on its grid).
    let norm = {
        let mut v: Vec<f64> = tpl.rest_wave_aa.iter().map(|&w| analytic(w)).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let level = cfg.flux.centre / norm;
    let mut worst_pix = 0.0f64;
    let mut worst_v = 0.0f64;
    for i in 0..model.geometry.len() {
        let v_true = model.geometry[i].v_kms;
        let (f, good) = model.noiseless(i);
        let model_at = |v: f64, w: f64| level * analytic(w / (z1 * (1.0 + v / C)));
        // Pixel values against the analytic spectrum.
        for k in (0..f.len()).filter(|&k| good[k]) {
            worst_pix =
                worst_pix.max((f[k] - model_at(v_true, model.wave_aa[k])).abs() / cfg.flux.centre);
        }
        // Least-squares velocity of the mock spectrum against the analytic model (Gauss-Newton).
        let mut v = v_true + 7.0;
        for _ in 0..8 {
            let (mut num, mut den) = (0.0, 0.0);
            for k in (0..f.len()).filter(|&k| good[k]) {
                let w = model.wave_aa[k];
                let m0 = model_at(v, w);
                let dm = (model_at(v + 0.01, w) - model_at(v - 0.01, w)) / 0.02;
                num += (f[k] - m0) * dm;
                den += dm * dm;
            }
            v += num / den;
        }
        worst_v = worst_v.max((v - v_true).abs());
    }
    assert!(
        worst_pix < 2e-4,
        "spline error {worst_pix} of the continuum"
    );
    assert!(worst_v < 0.002, "velocity recovered to {worst_v} km/s");
    // The mock spans both signs.
    assert!(model.geometry[0].v_kms > 150.0 && model.geometry[56].v_kms < -150.0);
}

#[test]
fn mastar_template_reaches_the_expected_wavelengths() {
    // A09's rest range 3626.5–10315 Å lands on 3729–10606 Å at z = 0.0282: the blue end of
    // the MaNGA grid has no template and is masked, the red end is covered.
    let cfg = load_mock("paper-1d").unwrap();
    let model = MockModel::new(&cfg, None).unwrap();
    let (f, good) = model.noiseless(model.ref_index());
    let first = good.iter().position(|&g| g).unwrap();
    let w0 = model.wave_aa[first];
    assert!(
        (w0 - 3626.5 * 1.0282).abs() < 1.5,
        "first covered pixel at {w0} Å"
    );
    assert!(good[first..].iter().all(|&g| g));
    // Normalised to the configured continuum level.
    let mut v: Vec<f64> = f[first..].to_vec();
    v.sort_by(f64::total_cmp);
    assert!((v[v.len() / 2] / cfg.flux.centre - 1.0).abs() < 0.03);
}
