//! The realistic mock family (docs/mocks.md) against analytic answers: the noise's spatial
//! correlation and per-spaxel variance, the LOSVD's width, flux and centroid, the gas lines'
//! equivalent width and velocity, the sky residuals' observed wavelength and amplitude,
//! determinism across thread counts, and the bundled configurations' S/N coverage.

use velmap::consts::C_KMS;
use velmap::cube::Spectrum;
use velmap::mock::config::{Layout, Losvd, MockConfig};
use velmap::mock::losvd::mean_shift_kms;
use velmap::mock::{load_mock, MockModel, BUNDLED_MOCKS};
use velmap::templates::Template;

/// realistic-disc on a smaller hexagon (radius `r`, grid 2r + 3), without dead fibres.
fn small_disc(r: usize) -> MockConfig {
    let mut cfg = load_mock("realistic-disc").unwrap();
    let n = 2 * r + 3;
    cfg.layout = Layout::Hexagon {
        nx: n,
        ny: n,
        centre_x: n / 2,
        centre_y: n / 2,
        hex_radius_spaxels: r as f64,
        hex_orient_deg: 0.0,
    };
    cfg.defects.dead_fibres.clear();
    cfg
}

/// Per-pixel noise of every spaxel with data, in units of its sigma (covered, good pixels).
fn unit_noise(model: &MockModel, seed: u64) -> Vec<Option<(Vec<f64>, Vec<bool>)>> {
    let mock = model.realise(seed).unwrap();
    (0..model.geometry.len())
        .map(|i| {
            if !model.has_data(i) {
                return None;
            }
            let (f0, _) = model.noiseless(i);
            let s = mock.truth.noise_sigma[i];
            let f = mock.cube.flux_of(i);
            let good = mock.cube.good_of(i).to_vec();
            let iv = mock.cube.ivar_of(i);
            // IVAR is the per-spaxel variance only.
            for k in 0..f.len() {
                if good[k] {
                    assert!((iv[k] as f64 * s * s - 1.0).abs() < 1e-5);
                }
            }
            Some((
                (0..f.len()).map(|k| (f[k] as f64 - f0[k]) / s).collect(),
                good,
            ))
        })
        .collect()
}

#[test]
fn noise_has_mangas_spatial_correlation_and_each_spaxel_its_variance() {
    // rho(D) = exp(-(D/1.92)^2/2): 0.873 at D = 1, 0.581 at D = 2 (Westfall et al. 2019).
    let mut cfg = small_disc(14);
    cfg.sky_residuals = None;
    cfg.defects.bad_pixel_fraction = 0.0;
    let model = MockModel::new(&cfg, None).unwrap();
    let noise = unit_noise(&model, 3);
    let nx = model.nx;
    let (cx, cy) = (model.ref_x as i64, model.ref_y as i64);
    // Interior spaxels (the whole kernel inside the footprint): the infinite-grid answer.
    let interior = |x: i64, y: i64| ((x - cx) as f64).hypot((y - cy) as f64) <= 5.0;
    let rho = cfg.noise_correlation.as_ref().unwrap();
    for d in [1i64, 2] {
        let (mut sab, mut saa, mut sbb, mut n) = (0.0, 0.0, 0.0, 0usize);
        for y in cy - 6..=cy + 6 {
            for x in cx - 6..=cx + 6 {
                if !interior(x, y) || !interior(x + d, y) {
                    continue;
                }
                let (Some((a, ga)), Some((b, gb))) = (
                    &noise[(y as usize) * nx + x as usize],
                    &noise[(y as usize) * nx + (x + d) as usize],
                ) else {
                    continue;
                };
                for k in 0..a.len() {
                    if ga[k] && gb[k] {
                        sab += a[k] * b[k];
                        saa += a[k] * a[k];
                        sbb += b[k] * b[k];
                        n += 1;
                    }
                }
            }
        }
        let r = sab / (saa * sbb).sqrt();
        let expect = rho.rho(d as f64);
        // Standard error of a correlation coefficient, (1 - rho^2) / sqrt(n); pairs share
        // spaxels, so allow 6 of them with n halved.
        let tol = 6.0 * (1.0 - expect * expect) / (n as f64 / 2.0).sqrt();
        eprintln!("D = {d}: measured rho {r:.4}, expected {expect:.4} ± {tol:.4} (n = {n})");
        assert!(
            (r - expect).abs() < tol,
            "D = {d}: measured rho {r:.4}, expected {expect:.4} ± {tol:.4} (n = {n})"
        );
    }
    // Every spaxel, edges included, keeps unit variance (standard error sqrt(2 / n)).
    for (i, v) in noise.iter().enumerate() {
        let Some((z, g)) = v else { continue };
        let vals: Vec<f64> = z
            .iter()
            .zip(g)
            .filter(|(_, &g)| g)
            .map(|(z, _)| *z)
            .collect();
        let var = vals.iter().map(|z| z * z).sum::<f64>() / vals.len() as f64;
        let tol = 5.0 * (2.0 / vals.len() as f64).sqrt();
        assert!((var - 1.0).abs() < tol, "spaxel {i}: variance {var:.4}");
    }
}

/// A flat-continuum template with one Gaussian absorption line (sigma `sigma_t_kms`) on the
/// MaStar grid (4541 pixels, log10 step 1e-4 from 10^3.5595 Å).
fn one_line_template(line_aa: f64, sigma_t_kms: f64) -> Template {
    let wave: Vec<f64> = (0..4541)
        .map(|i| 10f64.powf(3.5595 + 1e-4 * i as f64))
        .collect();
    let flux: Vec<f64> = wave
        .iter()
        .map(|&w| {
            let u = C_KMS * (w / line_aa).ln();
            1.0 - 0.6 * (-0.5 * (u / sigma_t_kms).powi(2)).exp()
        })
        .collect();
    let n = wave.len();
    let spec = Spectrum {
        wave_aa: wave,
        flux,
        ivar: vec![1.0; n],
        good: vec![true; n],
    };
    Template::from_spectrum("one-line", &spec, 0.0, None).unwrap()
}

/// Zeroth, first and second moments of the line depth `1 - F/continuum` of the single spaxel of
/// a one-spaxel mock with `losvd`, in velocity about `line_aa` (km/s).
fn line_moments(losvd: Option<Losvd>, tpl: &Template, line_aa: f64) -> (f64, f64, f64) {
    let mut cfg = load_mock("paper-1d").unwrap();
    cfg.layout = Layout::MajorAxis { r_min: 0, r_max: 0 };
    cfg.redshift = 0.0;
    cfg.rotation.vc_kms = 0.0;
    cfg.rotation.s_out_kms_per_spaxel = 0.0;
    cfg.losvd = losvd;
    let model = MockModel::new(&cfg, Some(tpl)).unwrap();
    let (f, good) = model.noiseless(0);
    let cont = model.geometry[0].flux_level * tpl.flux.iter().cloned().fold(0.0, f64::max);
    let (mut m0, mut m1, mut m2) = (0.0, 0.0, 0.0);
    for (k, &w) in model.wave_aa.iter().enumerate() {
        let u = C_KMS * (w / line_aa).ln();
        if u.abs() > 3000.0 {
            continue;
        }
        assert!(good[k]);
        let d = 1.0 - f[k] / cont;
        m0 += d;
        m1 += d * u;
        m2 += d * u * u;
    }
    let mean = m1 / m0;
    (m0, mean, (m2 / m0 - mean * mean).sqrt())
}

fn gaussian(sigma_kms: f64, h3: f64, h4: f64) -> Option<Losvd> {
    Some(Losvd {
        sigma0_kms: sigma_kms,
        sigma_out_kms: sigma_kms,
        r_sigma_spaxels: 1.0,
        h3,
        h3_per_v_over_sigma: 0.0,
        h4,
    })
}

#[test]
fn losvd_broadens_by_quadrature_conserves_flux_and_h3_moves_the_centroid() {
    let line = 5500.0;
    let sigma_t = 60.0; // below MaNGA's 69 km/s pixel
    let tpl = one_line_template(line, sigma_t);
    let (ew0, mean0, s0) = line_moments(None, &tpl, line);
    assert!((s0 - sigma_t).abs() < 0.05, "unbroadened width {s0}");
    assert!(mean0.abs() < 0.05);
    for sigma in [30.0, 50.0, 150.0, 250.0] {
        let (ew, mean, s) = line_moments(gaussian(sigma, 0.0, 0.0), &tpl, line);
        let expect = sigma_t.hypot(sigma);
        assert!(
            (s - expect).abs() < 0.002 * expect,
            "sigma {sigma}: width {s:.3} vs {expect:.3}"
        );
        assert!(
            (ew / ew0 - 1.0).abs() < 1e-4,
            "sigma {sigma}: flux {ew} vs {ew0}"
        );
        assert!(mean.abs() < 0.05, "sigma {sigma}: centroid {mean}");
    }
    // h4 changes the shape, not the flux.
    let (ew, _, _) = line_moments(gaussian(150.0, 0.0, 0.1), &tpl, line);
    assert!((ew / ew0 - 1.0).abs() < 1e-4, "h4: flux {ew} vs {ew0}");
    // h3 > 0 moves the centroid redwards by sqrt(3) sigma h3 / (1 + h4 sqrt(3/8)).
    for (h3, h4) in [(0.1, 0.0), (-0.08, 0.05)] {
        let (_, mean, _) = line_moments(gaussian(150.0, h3, h4), &tpl, line);
        let expect = mean_shift_kms(150.0, h3, h4);
        assert!(
            mean * h3 > 0.0 && (mean - expect).abs() < 0.02 * expect.abs(),
            "h3 {h3}: centroid {mean:.2} vs {expect:.2}"
        );
    }
}

#[test]
fn gas_lines_have_the_configured_equivalent_width_and_velocity() {
    let mut cfg = small_disc(9);
    cfg.sky_residuals = None;
    let with = MockModel::new(&cfg, None).unwrap();
    let gas = cfg.gas.clone().unwrap();
    cfg.gas = None;
    let without = MockModel::new(&cfg, None).unwrap();
    let truth = with.truth();
    let z = cfg.redshift;
    let vref = with.geometry[with.ref_index()].v_kms;
    let mut checked = 0;
    for i in (0..with.geometry.len())
        .filter(|&i| with.has_data(i))
        .step_by(7)
    {
        let g = &with.geometry[i];
        let (fg, good) = with.noiseless(i);
        let (fs, _) = without.noiseless(i);
        let edges = velmap::mock::gas::pixel_edges(&with.wave_aa);
        let z1 = (1.0 + z) * (1.0 + g.gas_v_kms / C_KMS);
        let ha = 6564.608 * z1;
        let (mut flux, mut first) = (0.0, 0.0);
        for k in 0..fg.len() {
            let w = with.wave_aa[k];
            if (w - ha).abs() < 8.0 {
                assert!(good[k], "the gas lines are not flagged");
                let e = (fg[k] - fs[k]) * (edges[k + 1] - edges[k]);
                flux += e;
                first += e * w;
            }
        }
        let shift = (1.0 + z) * (1.0 + g.v_kms / C_KMS);
        let cont = velmap::mock::gas::ha_continuum(&with.wave_aa, &fs, &good, shift).unwrap();
        let ew = flux / (z1 * cont);
        // The configured profile, in the light radius.
        let r = truth.light_radius_spaxels[i];
        let expect = gas.ha_ew_out_aa
            + (gas.ha_ew_centre_aa - gas.ha_ew_out_aa) * (-r / gas.ew_r_spaxels).exp();
        assert!(
            (ew - expect).abs() < 2e-3 * expect,
            "spaxel {i}: EW {ew:.4} vs {expect:.4}"
        );
        assert!((truth.gas_ew_aa[i] - expect).abs() < 1e-9);
        // Centred at the gas velocity (co-rotating, scaled 1.15), not the stars'.
        assert!((first / flux - ha).abs() < 0.02, "spaxel {i}: centroid");
        assert!((g.gas_v_kms - gas.velocity_scale * g.v_kms).abs() < 1e-9);
        assert!((truth.gas_vel_kms[i] - (g.gas_v_kms - vref)).abs() < 1e-9);
        checked += 1;
    }
    assert!(checked > 20);
    // Counter-rotating gas: the opposite velocity field.
    let mut cfg = small_disc(9);
    cfg.gas.as_mut().unwrap().velocity_scale = -1.0;
    let m = MockModel::new(&cfg, None).unwrap();
    for g in m.geometry.iter().filter(|g| g.inside) {
        assert!((g.gas_v_kms + g.v_kms).abs() < 1e-9);
    }
}

#[test]
fn sky_residuals_sit_at_fixed_observed_wavelengths_with_the_configured_amplitude() {
    use velmap::mock::sky_residuals::SKY_LINES_AA;
    let cfg = small_disc(9);
    let amp = cfg.sky_residuals.as_ref().unwrap().amplitude_sigma;
    let with = MockModel::new(&cfg, None).unwrap();
    let mut cfg0 = cfg.clone();
    cfg0.sky_residuals = None;
    let without = MockModel::new(&cfg0, None).unwrap();
    let (a, b) = (with.realise(4).unwrap(), without.realise(4).unwrap());
    let wave = &with.wave_aa;
    let (mut zs, mut z2, mut n) = (0.0, 0.0, 0usize);
    for i in (0..with.geometry.len()).filter(|&i| with.has_data(i)) {
        let (fa, fb) = (a.cube.flux_of(i), b.cube.flux_of(i));
        let d: Vec<f64> = fa.iter().zip(fb).map(|(x, y)| (*x - *y) as f64).collect();
        // Same noise (the residuals have their own random stream): the difference is the
        // residual alone, zero away from the sky lines.
        assert!(d[1000..1200].iter().all(|v| v.abs() < 1e-5));
        let sigma = a.truth.noise_sigma[i];
        // Each line an instrumental-width Gaussian at its fixed observed wavelength, whatever the
        // spaxel's velocity: amplitudes fitted on each line's core, the sum of all of them
        // leaves nothing behind anywhere in the spectrum.
        let gauss = |line: f64, k: usize| {
            let s = with.fwhm_aa(line) / 2.3548;
            (-0.5 * ((wave[k] - line) / s).powi(2)).exp()
        };
        // Joint least squares of the 18 amplitudes (the NaD pair overlaps) over the lines' cores.
        let nl = SKY_LINES_AA.len();
        let cols: Vec<Vec<f64>> = SKY_LINES_AA
            .iter()
            .map(|(_, line, _)| (0..d.len()).map(|k| gauss(*line, k)).collect())
            .collect();
        let core: Vec<usize> = (0..d.len())
            .filter(|&k| cols.iter().any(|c| c[k] > 0.3))
            .collect();
        let mut m = vec![vec![0.0; nl + 1]; nl];
        for p in 0..nl {
            for q in 0..nl {
                m[p][q] = core.iter().map(|&k| cols[p][k] * cols[q][k]).sum();
            }
            m[p][nl] = core.iter().map(|&k| cols[p][k] * d[k]).sum();
        }
        for p in 0..nl {
            for r in 0..nl {
                if r != p {
                    let f = m[r][p] / m[p][p];
                    for c in p..=nl {
                        m[r][c] -= f * m[p][c];
                    }
                }
            }
        }
        let ah: Vec<f64> = (0..nl).map(|p| m[p][nl] / m[p][p]).collect();
        let model: Vec<f64> = (0..d.len())
            .map(|k| (0..nl).map(|p| ah[p] * cols[p][k]).sum())
            .collect();
        let amax = ah.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        for (p, (_, _, weight)) in SKY_LINES_AA.iter().enumerate() {
            let z = ah[p] / (amp * weight * sigma);
            zs += z;
            z2 += z * z;
            n += 1;
        }
        for k in 0..d.len() {
            let r = d[k] - model[k];
            assert!(
                r.abs() < 1e-3 * amax + 2e-5,
                "spaxel {i}, {:.2} Å: residual {r}",
                wave[k]
            );
        }
    }
    // The amplitudes are amp × weight × N(0, 1) noise sigmas.
    let (mean, rms) = (zs / n as f64, (z2 / n as f64).sqrt());
    assert!(mean.abs() < 5.0 / (n as f64).sqrt(), "mean {mean}");
    assert!(
        (rms - 1.0).abs() < 5.0 * (0.5 / n as f64).sqrt(),
        "rms {rms} (n = {n})"
    );
}

#[test]
fn realistic_mock_is_the_same_for_one_and_two_threads() {
    let cfg = small_disc(8);
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| velmap::mock::simulate(&cfg, seed, None).unwrap())
    };
    let (a, b, c) = (run(1, 11), run(2, 11), run(2, 12));
    assert_eq!(a.cube.flux, b.cube.flux);
    assert_eq!(a.cube.ivar, b.cube.ivar);
    assert_eq!(a.cube.good, b.cube.good);
    assert_ne!(a.cube.flux, c.cube.flux);
}

#[test]
fn bundled_realistic_mocks_cover_every_snr_bin_and_paper_mocks_have_none_of_it() {
    let names: Vec<&str> = BUNDLED_MOCKS
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| n.starts_with("realistic-"))
        .collect();
    assert!(names.len() >= 5, "{names:?}");
    for name in names {
        let cfg = load_mock(name).unwrap();
        assert!(cfg.losvd.is_some() && cfg.noise_correlation.is_some() && cfg.gas.is_some());
        let model = MockModel::new(&cfg, None).unwrap();
        let t = model.truth();
        let n_data = (0..t.snr.len()).filter(|&i| model.has_data(i)).count();
        assert!((2500..3000).contains(&n_data), "{name}: {n_data} spaxels");
        let bins = [2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 20.0, f64::INFINITY];
        for w in bins.windows(2) {
            let k = (0..t.snr.len())
                .filter(|&i| model.has_data(i) && t.snr[i] >= w[0] && t.snr[i] < w[1])
                .count();
            assert!(
                k >= 100,
                "{name}: S/N bin [{}, {}) holds {k} spaxels",
                w[0],
                w[1]
            );
        }
        // The kinematic centre is off the grid, the truth relative to the reference spaxel.
        assert_eq!(t.vel_kms[model.ref_index()], 0.0);
        let [ox, oy] = cfg.disc.as_ref().unwrap().centre_offset_spaxels;
        assert!(ox.fract() != 0.0 && oy.fract() != 0.0);
        let w: f64 = t.weights.iter().map(|v| v[model.ref_index()]).sum();
        assert!((w - 1.0).abs() < 1e-12);
    }
    for name in ["paper-1d", "paper-2d"] {
        let cfg = load_mock(name).unwrap();
        assert!(!cfg.needs_synthesis());
        assert!(cfg.noise_correlation.is_none() && cfg.gas.is_none());
        assert!(cfg.sky_residuals.is_none() && cfg.light.is_none());
    }
}

#[test]
fn a_bad_realistic_field_is_one_sentence_naming_it() {
    let text = BUNDLED_MOCKS
        .iter()
        .find(|(n, _)| *n == "realistic-disc")
        .unwrap()
        .1;
    for (from, to, field) in [
        (
            "sigma0_kms = 180.0",
            "sigma0_kms = -5.0",
            "losvd.sigma0_kms",
        ),
        (
            "length_spaxels = 1.92",
            "length_spaxels = 0.0",
            "noise_correlation.length_spaxels",
        ),
        ("axis_ratio = 0.8", "axis_ratio = 1.5", "light.axis_ratio"),
        (
            "ha_ew_out_aa = 15.0",
            "ha_ew_out_aa = -1.0",
            "gas.ha_ew_out_aa",
        ),
    ] {
        assert!(text.contains(from), "{from}");
        let bad = text.replace(from, to);
        let e = MockConfig::from_toml(&bad, std::path::Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains(field), "{e}");
    }
}
