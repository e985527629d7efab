//! The Gaussian edge likelihood.
//!
//! For an edge with residual r = dv_e − (w_b − w_a) and variance V = σ_e²:
//! ℓ = −r² / (2V) − ½ ln V (constants dropped). Its Fisher information is 1/V for the
//! location and 1/(2V²) for the variance.

/// Log likelihood of one edge and its derivatives: returns `(ℓ, ∂ℓ/∂r, ∂ℓ/∂V)`.
#[inline]
pub fn edge_logp(r: f64, var: f64) -> (f64, f64, f64) {
    let q = r * r / var;
    (
        -0.5 * q - 0.5 * var.ln(),
        -r / var,
        0.5 * q / var - 0.5 / var,
    )
}

/// Fisher information of one edge: `(I_location, I_variance)`.
#[inline]
pub fn edge_fisher(var: f64) -> (f64, f64) {
    (1.0 / var, 0.5 / (var * var))
}
