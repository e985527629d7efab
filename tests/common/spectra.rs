//! Helpers of the synthetic-spectrum tests: the MaNGA wavelength grid and a deterministic
//! generator.

/// The MaNGA LOGCUBE grid: 4563 pixels, log10 step 1e-4 from 3621.596 Å.
pub fn manga_grid() -> Vec<f64> {
    (0..4563)
        .map(|i| 10f64.powf(3621.596f64.log10() + 1e-4 * i as f64))
        .collect()
}

/// Deterministic pseudo-random numbers (a 64-bit linear congruential generator).
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller, one value per two uniforms).
    pub fn gauss(&mut self) -> f64 {
        let (u1, u2) = (self.next().max(1e-300), self.next());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// The noiseless spectrum of spaxel `i` of a mock, with a flat inverse variance of S/N 100 at
/// its median flux (the weights of a pair estimate, without noise in the pixels): the
/// spectra of the noiseless pair tests (xcorr_population, xcorr_which_velocity).
pub fn noiseless_spectrum(model: &velmap::mock::MockModel, i: usize) -> velmap::cube::Spectrum {
    let (flux, good) = model.noiseless(i);
    let mut sorted: Vec<f64> = flux.clone();
    sorted.sort_by(f64::total_cmp);
    let sigma = sorted[sorted.len() / 2] / 100.0;
    velmap::cube::Spectrum {
        wave_aa: model.wave_aa.clone(),
        ivar: vec![1.0 / (sigma * sigma); flux.len()],
        flux,
        good,
    }
}

/// paper-1d along its major axis from the centre to 15 spaxels out, with the bundled 9 Gyr
/// solar MaStar SSP everywhere (no population gradient): the mock of the noiseless pair
/// tests (xcorr_which_velocity, xcorr_shared_noise), which set its LOSVD.
pub fn one_ssp_major_axis() -> velmap::mock::config::MockConfig {
    let mut cfg = velmap::mock::load_mock("paper-1d").unwrap();
    cfg.layout = velmap::mock::config::Layout::MajorAxis {
        r_min: 0,
        r_max: 15,
    };
    cfg.population.centre_template = "MaStar-SSP-A09.000-Z+0.00".into();
    cfg.population.outer_template = "MaStar-SSP-A09.000-Z+0.00".into();
    cfg
}

/// The noiseless centre and outermost spectra of [`one_ssp_major_axis`] with a Gaussian LOSVD
/// of `sigma_kms` everywhere, the true velocity difference between them (km/s), and the
/// mock's redshift: the pair of the noisy pair tests (xcorr_bin_weights, xcorr_shared_noise),
/// which add their own noise.
pub fn gaussian_pair(sigma_kms: f64) -> ([velmap::cube::Spectrum; 2], f64, f64) {
    let mut cfg = one_ssp_major_axis();
    cfg.losvd = Some(velmap::mock::config::Losvd {
        sigma0_kms: sigma_kms,
        sigma_out_kms: sigma_kms,
        r_sigma_spaxels: 5.0,
        h3: 0.0,
        h3_per_v_over_sigma: 0.0,
        h4: 0.0,
    });
    let model = velmap::mock::MockModel::new(&cfg, None).unwrap();
    let last = model.geometry.len() - 1;
    let truth = model.geometry[last].v_kms - model.geometry[0].v_kms;
    let clean = [
        noiseless_spectrum(&model, 0),
        noiseless_spectrum(&model, last),
    ];
    (clean, truth, cfg.redshift)
}
