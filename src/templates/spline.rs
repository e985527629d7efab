//! Accurate evaluation of a uniformly sampled spectrum between its pixels: band-limited
//! (Fourier) upsampling ([`upsample_bandlimited`]) and a natural cubic spline ([`CubicSpline`]).

/// Upsampling factor of the band-limited interpolation applied to uniformly sampled templates.
pub const UPSAMPLE: usize = 8;

/// Band-limited upsampling of uniformly spaced samples `y` by `k`: returns `k (n - 1) + 1`
/// values at spacing `1/k` (in pixels), agreeing with `y` at every `k`-th point. The samples are
/// mirror-extended to length `2n` (continuous periodic extension) and zero-padded in Fourier space.
pub fn upsample_bandlimited(y: &[f64], k: usize) -> Vec<f64> {
    let n = y.len();
    if k <= 1 || n < 4 {
        return y.to_vec();
    }
    let up = Upsampler::new(n, k);
    up.upsample(&up.spectrum(y))
}

/// The two transforms of [`upsample_bandlimited`] for `n` samples and factor `k`, planned once,
/// so that a caller can change the spectrum in between (e.g. multiply it by the Fourier
/// transform of a broadening kernel: a convolution of the band-limited signal).
#[derive(Clone)]
pub struct Upsampler {
    n: usize,
    k: usize,
    fwd: std::sync::Arc<dyn realfft::RealToComplex<f64>>,
    inv: std::sync::Arc<dyn realfft::ComplexToReal<f64>>,
}

impl std::fmt::Debug for Upsampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Upsampler(n = {}, k = {})", self.n, self.k)
    }
}

impl Upsampler {
    /// Plans for `n >= 4` samples upsampled `k >= 1`-fold.
    pub fn new(n: usize, k: usize) -> Self {
        assert!(n >= 4 && k >= 1, "Upsampler needs n >= 4 and k >= 1");
        let mut planner = realfft::RealFftPlanner::<f64>::new();
        Self {
            n,
            k,
            fwd: planner.plan_fft_forward(2 * n),
            inv: planner.plan_fft_inverse(2 * n * k),
        }
    }

    /// The `n + 1` Fourier coefficients of the `2n` mirror-extended samples (unnormalised
    /// forward transform): bin `j` is the angular frequency `pi j / n` per sample.
    pub fn spectrum(&self, y: &[f64]) -> Vec<realfft::num_complex::Complex<f64>> {
        assert_eq!(y.len(), self.n, "Upsampler planned for another length");
        let mut ext: Vec<f64> = y.iter().copied().chain(y.iter().rev().copied()).collect();
        let mut spec = self.fwd.make_output_vec();
        self.fwd
            .process(&mut ext, &mut spec)
            .expect("FFT sizes match");
        spec
    }

    /// The `k (n - 1) + 1` values at spacing `1/k` of the band-limited signal whose mirror
    /// spectrum is `spec` (from [`Self::spectrum`], possibly modified).
    pub fn upsample(&self, spec: &[realfft::num_complex::Complex<f64>]) -> Vec<f64> {
        let n = self.n;
        assert_eq!(spec.len(), n + 1, "Upsampler planned for another length");
        let mut padded = self.inv.make_input_vec();
        padded[..n].copy_from_slice(&spec[..n]);
        // The Nyquist bin of the short transform is shared by +n and -n in the long one.
        padded[n] = realfft::num_complex::Complex::new(0.5 * spec[n].re, 0.0);
        padded[0].im = 0.0;
        let mut out = self.inv.make_output_vec();
        self.inv
            .process(&mut padded, &mut out)
            .expect("FFT sizes match");
        let scale = 1.0 / (2 * n) as f64;
        out.truncate(self.k * (n - 1) + 1);
        out.iter_mut().for_each(|v| *v *= scale);
        out
    }
}

/// A natural cubic interpolating spline through `(x_i, y_i)`, `x` strictly increasing.
#[derive(Debug, Clone)]
pub struct CubicSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl CubicSpline {
    /// Build the spline (O(n), tridiagonal solve). Panics if lengths differ or n < 2.
    pub fn new(x: Vec<f64>, y: Vec<f64>) -> Self {
        let n = x.len();
        assert!(
            n >= 2 && y.len() == n,
            "CubicSpline needs at least two matching points"
        );
        let mut m = vec![0.0; n];
        if n > 2 {
            // Solve h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}),
            // M_0 = M_{n-1} = 0 (Thomas algorithm).
            let k = n - 2;
            let mut diag = vec![0.0; k];
            let mut rhs = vec![0.0; k];
            let mut upper = vec![0.0; k];
            for j in 0..k {
                let i = j + 1;
                let h0 = x[i] - x[i - 1];
                let h1 = x[i + 1] - x[i];
                diag[j] = 2.0 * (h0 + h1);
                upper[j] = h1;
                rhs[j] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
            }
            for j in 1..k {
                let lower = x[j + 1] - x[j]; // h_{i-1} for row i = j + 1
                let w = lower / diag[j - 1];
                diag[j] -= w * upper[j - 1];
                rhs[j] -= w * rhs[j - 1];
            }
            m[k] = rhs[k - 1] / diag[k - 1];
            for j in (0..k - 1).rev() {
                m[j + 1] = (rhs[j] - upper[j] * m[j + 2]) / diag[j];
            }
        }
        Self { x, y, m }
    }

    /// The knots.
    pub fn knots(&self) -> &[f64] {
        &self.x
    }

    /// Index `i` of the interval `[x_i, x_{i+1}]` holding `t` (clamped to the ends).
    pub fn interval(&self, t: f64) -> usize {
        let n = self.x.len();
        match self.x.partition_point(|&v| v <= t) {
            0 => 0,
            p if p >= n => n - 2,
            p => p - 1,
        }
    }

    /// Value at `t` (extrapolates the end cubics outside the knots).
    pub fn eval(&self, t: f64) -> f64 {
        self.eval_in(self.interval(t), t)
    }

    /// Value at `t` in interval `i` (no search).
    pub fn eval_in(&self, i: usize, t: f64) -> f64 {
        let h = self.x[i + 1] - self.x[i];
        let a = (self.x[i + 1] - t) / h;
        let b = 1.0 - a;
        a * self.y[i]
            + b * self.y[i + 1]
            + ((a * a * a - a) * self.m[i] + (b * b * b - b) * self.m[i + 1]) * h * h / 6.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bandlimited_upsampling_is_exact_for_band_limited_signals() {
        // A cosine series with an even extension is band limited: reproduced exactly between pixels.
        let n = 200;
        let f = |u: f64| {
            let w = std::f64::consts::PI / n as f64;
            1.0 + 0.3 * (w * 17.0 * (u + 0.5)).cos() - 0.2 * (w * 90.0 * (u + 0.5)).cos()
        };
        let y: Vec<f64> = (0..n).map(|i| f(i as f64)).collect();
        let up = upsample_bandlimited(&y, 8);
        assert_eq!(up.len(), 8 * (n - 1) + 1);
        for (m, v) in up.iter().enumerate() {
            assert!((v - f(m as f64 / 8.0)).abs() < 1e-10, "m = {m}");
        }
    }

    #[test]
    fn spline_reproduces_cubics_and_knots() {
        // A natural spline interpolates its knots, and is exact for straight lines.
        let x: Vec<f64> = (0..20)
            .map(|i| i as f64 * 0.7 + (i as f64 * 0.3).sin() * 0.1)
            .collect();
        let y: Vec<f64> = x.iter().map(|v| 3.0 - 2.0 * v).collect();
        let s = CubicSpline::new(x.clone(), y.clone());
        for (a, b) in x.iter().zip(&y) {
            assert!((s.eval(*a) - b).abs() < 1e-12);
        }
        assert!((s.eval(4.321) - (3.0 - 2.0 * 4.321)).abs() < 1e-12);
        // Smooth function: fourth-order accurate in the interior.
        let x: Vec<f64> = (0..200).map(|i| i as f64 * 0.05).collect();
        let y: Vec<f64> = x.iter().map(|v| v.sin()).collect();
        let s = CubicSpline::new(x, y);
        for k in 0..100 {
            let t = 2.0 + k as f64 * 0.0537;
            assert!((s.eval(t) - t.sin()).abs() < 1e-6, "t = {t}");
        }
    }
}
