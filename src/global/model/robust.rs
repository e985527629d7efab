//! The Student-t edge likelihood of the `robust` model.
//!
//! For an edge with residual r = dv_e − (w_b − w_a), scale² V = σ_e² and ν degrees of
//! freedom: ℓ = −(ν+1)/2 · ln(1 + r²/(νV)) − ½ ln V (constants in ν dropped: ν is fixed by
//! the model file). Heavy tails let a wrong local estimate (a wrong correlation peak that
//! still passed the symmetry criterion) pull the map far less than under a Gaussian.
//! Fisher information: (ν+1)/((ν+3)V) for the location, ν/(2(ν+3)V²) for V.

/// Log likelihood of one edge and its derivatives: returns `(ℓ, ∂ℓ/∂r, ∂ℓ/∂V)`.
#[inline]
pub fn edge_logp(r: f64, var: f64, nu: f64) -> (f64, f64, f64) {
    let q = r * r / (nu * var);
    let l = -0.5 * (nu + 1.0) * q.ln_1p() - 0.5 * var.ln();
    let dr = -(nu + 1.0) * r / (nu * var + r * r);
    let dv = 0.5 * (nu + 1.0) * q / (1.0 + q) / var - 0.5 / var;
    (l, dr, dv)
}

/// Fisher information of one edge: `(I_location, I_variance)`.
#[inline]
pub fn edge_fisher(var: f64, nu: f64) -> (f64, f64) {
    (
        (nu + 1.0) / ((nu + 3.0) * var),
        nu / (2.0 * (nu + 3.0) * var * var),
    )
}
