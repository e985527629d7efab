//! Probabilistic models of the global fit: the model files, the parameter layout, the log
//! posterior density with its analytic gradient, and a positive-definite (Fisher) Hessian.
//!
//! # The model (full mathematics in `docs/global.md`)
//!
//! Nodes i with velocities v_i (km/s, v_ref = 0). Each spaxel's spectrum carries a noise
//! offset η_i ~ N(0, ω_i²) shared by all of its edges, so the data see w_i = v_i + η_i:
//!
//! dv_e = w_b − w_a + ξ_e,   ξ_e ~ Gaussian or Student-t_ν with scale σ_e,
//! σ_e² = (s σ_local,e)² + τ²,   ω_i² = (s c_i)² + σ_sys²,
//!
//! where c_i² = k_ν² φ/(1 − φ) · σ̃_i² (k_ν = sqrt(ν/(ν−2)) turns the t scale into an sd),
//! φ the shared fraction of a spaxel's noise variance
//! (model file), σ̃_i² the mean over node i's edges of its share of σ_local,e² (split between
//! the two spaxels by inverse S/N²), and σ_sys (km/s, model file) the sd of a per-spaxel
//! systematic offset (template mismatch), not scaled by s. The η are invisible in cycle
//! closures (they cancel around any cycle), so they cannot be learnt from the data: φ and
//! σ_sys are priors (calibration in `docs/global.md`), and s, τ are learnt from the cycles.
//!
//! Without a spatial prior (`gaussian`, `robust`) the posterior of v is that of w plus
//! independent N(0, ω_i²) noise (and the reference's η, which shifts the whole map): the
//! sampler explores (w, ln s, ln τ) and the η are drawn afterwards. With the CAR prior
//! (`smooth`) the prior is on v, so η_i = ω_i ζ_i, ζ_i ~ N(0, 1), are sampled too.

pub mod choice;
pub mod field;
pub mod gaussian;
pub mod modulation;
pub mod robust;
pub mod smooth;

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::graph::Graph;
use crate::cube::correlation::SpatialCorrelation;
use crate::{Error, Result};
use modulation::{EdgeCovariates, ScaleModulation, N_GROUPS};

/// The edge likelihood family.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "snake_case")]
pub enum Likelihood {
    /// Gaussian edges.
    Gaussian,
    /// Student-t edges with `nu` degrees of freedom (fixed, > 0).
    StudentT {
        /// Degrees of freedom ν (dimensionless).
        nu: f64,
    },
}

/// Prior of a positive hyperparameter (or its fixed value).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "prior", rename_all = "snake_case")]
pub enum HyperPrior {
    /// Not learnt: held at `value`.
    Fixed {
        /// The value (unit of the parameter).
        value: f64,
    },
    /// ln x ~ N(mu, sigma²).
    Lognormal {
        /// Mean of ln x.
        mu: f64,
        /// Sd of ln x.
        sigma: f64,
    },
    /// x ~ |N(0, scale²)|.
    Halfnormal {
        /// Scale (unit of the parameter).
        scale: f64,
    },
}

/// The error model σ_e² = (s σ̂_e)² + τ², with σ̂_e the local σ or its shrunk value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ErrorModel {
    /// s: multiplies the local σ (dimensionless).
    pub scale: HyperPrior,
    /// τ: floor added in quadrature, km/s.
    pub floor_kms: HyperPrior,
    /// ν₀, the prior degrees of freedom of an edge's true error scale (dimensionless; 0 =
    /// take the local σ as exact). The local σ of an edge whose `n_bins_pass` = n bins
    /// passed is a small-sample estimate with k = n − 1 degrees of freedom; with a scaled
    /// inverse-χ² prior of ν₀ degrees of freedom centred on the prediction from the two
    /// spaxels' S/N, σ_pred² = a² (S/N_a⁻² + S/N_b⁻²), its posterior-mean scale is
    /// σ̂_e² = (k σ_local² + ν₀ σ_pred²)/(k + ν₀). a² is the median over the usable edges of
    /// σ_local² / (S/N_a⁻² + S/N_b⁻²). Default 0.
    #[serde(default)]
    pub sigma_prior_dof: f64,
    /// Whether σ̂_e is turned into the error of the edge's estimate, σ̂_e/√n with n =
    /// `n_bins_pass` (dimensionless switch; default false = the spread of the bins taken as
    /// the edge's error, the paper's σ). The local estimate is the mean of the n passing
    /// bins' estimates, whose noise (different wavelength ranges) is independent, so its
    /// error is the bins' spread over √n; applied after the shrinkage (which estimates the
    /// per-bin variance).
    #[serde(default)]
    pub error_of_mean: bool,
    /// Learnt modulation of s by edge kind and S/N (`[error_model.modulation]`; see
    /// [`modulation`]). Default: none (one s for every edge).
    #[serde(default)]
    pub modulation: ScaleModulation,
}

/// The noise shared by the edges of a spaxel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SharedNoise {
    /// φ: fraction of a spaxel's noise variance shared by all its edges (0 ≤ φ < 1).
    pub fraction: f64,
    /// σ_sys: sd of a per-spaxel systematic offset, km/s (default 0), e.g. from the template
    /// mismatch of a population gradient; it enters all edges of a spaxel, so the cycles
    /// cannot learn it and it is not scaled by s.
    #[serde(default)]
    pub sys_kms: f64,
    /// ℓ: correlation length of the η field, spaxels, or `"cube"` (see [`CorrelationLength`]);
    /// default 0 = independent per spaxel. With ℓ > 0 the η drawn after the sampler are a
    /// Gaussian random field with correlation exp(−D²/(2ℓ²)) between spaxels D apart (see
    /// [`field`]): a cube's noise is correlated between spaxels, so the noise offsets of nearby
    /// spectra are too. Needs the η drawn after sampling (no spatial prior).
    #[serde(default)]
    pub correlation_length_spaxels: CorrelationLength,
}

/// The correlation length ℓ of the η field (`shared_noise.correlation_length_spaxels`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CorrelationLength {
    /// A fixed length, spaxels (a number in the model file; 0 = independent η).
    Spaxels(f64),
    /// `"cube"` in the model file: the Gaussian length L of the fitted cube's own noise
    /// correlation (`cube::correlation`: its `*CORREL` table, else MaNGA's L = 1.92 of
    /// Westfall et al. 2019 §6.2), set by [`ModelSpec::with_noise_correlation`] (through
    /// [`choice::ModelChoice::for_cube`]) where the cube is read (`velmap fit`, `survey`,
    /// `validate`, `velmap.fit`). A graph fit without a cube (an edge CSV
    /// file) has the default L = 1.92, as a cube without a table.
    Cube,
}

impl Default for CorrelationLength {
    fn default() -> Self {
        CorrelationLength::Spaxels(0.0)
    }
}

impl CorrelationLength {
    /// ℓ in spaxels (`Cube` unresolved: the default L of a cube without a table).
    pub fn spaxels(self) -> f64 {
        match self {
            CorrelationLength::Spaxels(l) => l,
            CorrelationLength::Cube => SpatialCorrelation::westfall().length_spaxels,
        }
    }
}

impl Serialize for CorrelationLength {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            CorrelationLength::Spaxels(l) => s.serialize_f64(*l),
            CorrelationLength::Cube => s.serialize_str("cube"),
        }
    }
}

impl<'de> Deserialize<'de> for CorrelationLength {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Raw {
            Number(f64),
            Word(String),
        }
        match Raw::deserialize(d)? {
            Raw::Number(l) => Ok(CorrelationLength::Spaxels(l)),
            Raw::Word(w) if w == "cube" => Ok(CorrelationLength::Cube),
            Raw::Word(w) => Err(serde::de::Error::custom(format!(
                "shared_noise.correlation_length_spaxels must be a length in spaxels or \"cube\", not \"{w}\""
            ))),
        }
    }
}

impl SharedNoise {
    /// Whether any shared per-spaxel term is present.
    pub fn any(&self) -> bool {
        self.fraction > 0.0 || self.sys_kms > 0.0
    }
}

/// The intrinsic-CAR spatial prior.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Smoothness {
    /// Whether the prior is used.
    pub enabled: bool,
    /// Spaxels whose centres are at most this far apart are neighbours, spaxels.
    pub radius_spaxels: f64,
    /// Half-normal prior scale of σ_car = λ^{−1/2}, km/s.
    pub sd_prior_scale_kms: f64,
}

/// Posterior predictive check settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PpcSettings {
    /// An edge (or triangle) is an outlier when |standardised residual| exceeds this.
    pub outlier_z: f64,
}

/// A model file (`models/global/*.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSpec {
    /// Model name.
    pub name: String,
    /// One-paragraph description.
    pub description: String,
    /// Edge likelihood.
    pub likelihood: Likelihood,
    /// Error model.
    pub error_model: ErrorModel,
    /// Shared per-spaxel noise.
    pub shared_noise: SharedNoise,
    /// Spatial prior.
    pub smoothness: Smoothness,
    /// Posterior predictive checks.
    pub ppc: PpcSettings,
}

const BUILTIN: [(&str, &str); 4] = [
    (
        "gaussian",
        include_str!("../../../models/global/gaussian.toml"),
    ),
    ("robust", include_str!("../../../models/global/robust.toml")),
    (
        "realistic",
        include_str!("../../../models/global/realistic.toml"),
    ),
    ("smooth", include_str!("../../../models/global/smooth.toml")),
];

impl ModelSpec {
    /// Names of the built-in models.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN.iter().map(|b| b.0).collect()
    }

    /// A built-in model by name (`gaussian`, `robust`, `realistic`, `smooth`).
    pub fn builtin(name: &str) -> Result<ModelSpec> {
        let (_, text) = BUILTIN.iter().find(|b| b.0 == name).ok_or_else(|| {
            Error::config(format!(
                "unknown model {name:?}: give one of {} or the path of a model TOML file",
                Self::builtin_names().join(", ")
            ))
        })?;
        Self::parse(text, Path::new(name))
    }

    /// This model for a cube whose noise correlation is `c`: a `"cube"` correlation length of
    /// the η field becomes c's length L (spaxels); a number stays as it is.
    pub fn with_noise_correlation(mut self, c: &SpatialCorrelation) -> ModelSpec {
        if self.shared_noise.correlation_length_spaxels == CorrelationLength::Cube {
            self.shared_noise.correlation_length_spaxels =
                CorrelationLength::Spaxels(c.length_spaxels);
        }
        self
    }

    /// A built-in name, or a path to a TOML file.
    pub fn load(name_or_path: &str) -> Result<ModelSpec> {
        let p = Path::new(name_or_path);
        if p.exists() || name_or_path.ends_with(".toml") {
            let text = std::fs::read_to_string(p)
                .map_err(|e| Error::input(p, format!("cannot read model file: {e}")))?;
            Self::parse(&text, p)
        } else {
            Self::builtin(name_or_path)
        }
    }

    /// Parses and checks a model file's text; errors name `path`.
    pub fn parse(text: &str, path: &Path) -> Result<ModelSpec> {
        let spec: ModelSpec = toml::from_str(text)
            .map_err(|e| Error::input(path, format!("is not a valid model file: {e}")))?;
        spec.check().map_err(|m| Error::input(path, m))?;
        Ok(spec)
    }

    fn check(&self) -> std::result::Result<(), String> {
        if let Likelihood::StudentT { nu } = self.likelihood {
            if !(nu > 0.0 && nu.is_finite()) {
                return Err(format!("likelihood nu must be positive, got {nu}"));
            }
        }
        for (what, p) in [
            ("error_model.scale", self.error_model.scale),
            ("error_model.floor_kms", self.error_model.floor_kms),
        ] {
            let ok = match p {
                HyperPrior::Fixed { value } => value >= 0.0 && value.is_finite(),
                HyperPrior::Lognormal { mu, sigma } => mu.is_finite() && sigma > 0.0,
                HyperPrior::Halfnormal { scale } => scale > 0.0 && scale.is_finite(),
            };
            if !ok {
                return Err(format!("{what} has an invalid prior {p:?}"));
            }
        }
        let d = self.error_model.sigma_prior_dof;
        if !(d >= 0.0 && d.is_finite()) {
            return Err(format!(
                "error_model.sigma_prior_dof must be 0 or positive, got {d}"
            ));
        }
        if let HyperPrior::Fixed { value } = self.error_model.scale {
            if value <= 0.0 {
                return Err("error_model.scale fixed value must be positive".into());
            }
        }
        if !(self.shared_noise.sys_kms.is_finite() && self.shared_noise.sys_kms >= 0.0) {
            return Err(format!(
                "shared_noise.sys_kms must be a finite number ≥ 0, got {}",
                self.shared_noise.sys_kms
            ));
        }
        let ell = self.shared_noise.correlation_length_spaxels.spaxels();
        if !(ell.is_finite() && ell >= 0.0) {
            return Err(format!(
                "shared_noise.correlation_length_spaxels must be 0 or positive, got {ell}"
            ));
        }
        if ell > 0.0 && self.smoothness.enabled {
            return Err("shared_noise.correlation_length_spaxels needs the η drawn after sampling: not with the spatial prior (smoothness.enabled = true)".into());
        }
        if !(0.0..1.0).contains(&self.shared_noise.fraction) {
            return Err(format!(
                "shared_noise.fraction must be in [0, 1), got {}",
                self.shared_noise.fraction
            ));
        }
        if self.smoothness.enabled
            && !(self.smoothness.radius_spaxels > 0.0 && self.smoothness.sd_prior_scale_kms > 0.0)
        {
            return Err("smoothness.radius_spaxels and sd_prior_scale_kms must be positive".into());
        }
        if !(self.ppc.outlier_z > 0.0) {
            return Err("ppc.outlier_z must be positive".into());
        }
        let md = &self.error_model.modulation;
        if !(md.prior_sd > 0.0 && md.prior_sd.is_finite()) {
            return Err(format!(
                "error_model.modulation.prior_sd must be positive, got {}",
                md.prior_sd
            ));
        }
        if md.any() {
            let floor_zero =
                matches!(self.error_model.floor_kms, HyperPrior::Fixed { value } if value == 0.0);
            let scale_learnt = !matches!(self.error_model.scale, HyperPrior::Fixed { .. });
            if !floor_zero || !scale_learnt || self.smoothness.enabled {
                return Err("error_model.modulation needs a learnt scale, floor_kms fixed at 0 and no spatial prior (smoothness.enabled = false)".into());
            }
        }
        Ok(())
    }
}

/// An edge of the active subgraph.
#[derive(Debug, Clone, Copy)]
pub struct ModelEdge {
    /// Active index of the first node.
    pub a: usize,
    /// Active index of the second node.
    pub b: usize,
    /// dv_e, km/s.
    pub d: f64,
    /// σ̂_e²: the local σ², or its shrunk value (see [`ErrorModel::sigma_prior_dof`]), km²/s².
    pub sl2: f64,
    /// Index of the edge in [`Graph::edges`].
    pub graph_edge: usize,
}

/// Where each quantity lives in the unconstrained parameter vector θ.
#[derive(Debug, Clone, Serialize)]
pub struct Layout {
    /// Parameter index of each active node's velocity (w or v); `None` for the reference.
    pub vel: Vec<Option<usize>>,
    /// Index of ζ_0 (smooth model with shared noise), ζ for all active nodes follow.
    pub zeta: Option<usize>,
    /// Index of ln s if learnt.
    pub log_s: Option<usize>,
    /// Index of ln τ if learnt.
    pub log_tau: Option<usize>,
    /// Index of γ_1, the first of the N_GROUPS − 1 log scale ratios (modulation by kind).
    pub log_ratio: Option<usize>,
    /// Index of β, the S/N slope of the scale (modulation by S/N).
    pub snr_slope: Option<usize>,
    /// Index of ln λ (smooth model).
    pub log_lambda: Option<usize>,
    /// Total dimension.
    pub dim: usize,
}

/// A model bound to a graph: evaluates the log posterior and its gradient.
#[derive(Debug, Clone)]
pub struct Model {
    /// The model file.
    pub spec: ModelSpec,
    /// Number of nodes of the graph.
    pub n_nodes: usize,
    /// Graph node of each active node (those connected to the reference).
    pub active: Vec<usize>,
    /// Active index of each graph node.
    pub node_to_active: Vec<Option<usize>>,
    /// Active index of the reference.
    pub ref_active: usize,
    /// Usable edges between active nodes.
    pub edges: Vec<ModelEdge>,
    /// k_ν² σ̃_i², km²/s², per active node: the unit of ω_i² (see [`Model::omega`]).
    pub omega_base2: Vec<f64>,
    /// How σ_e² is evaluated (precomputed per edge where the hyperparameters allow).
    pub edge_scale: EdgeScale,
    /// Per-edge group, S/N covariate and node share of the scale modulation (empty without
    /// modulation).
    pub cov: EdgeCovariates,
    /// The coherent field of the η drawn after sampling (`shared_noise.correlation_length_spaxels`
    /// > 0), at the active nodes.
    pub field: Option<field::CoherentField>,
    /// Share of edge e's local variance attributed to its first node (by inverse S/N², see
    /// [`Model::omega`]), aligned with `edges`; kept only with modulation.
    pub share_a: Vec<f64>,
    /// Spatial neighbour pairs (active indices) for the CAR prior.
    pub car_pairs: Vec<(usize, usize)>,
    /// Rank m − k of the CAR precision.
    pub car_rank: f64,
    /// Parameter layout.
    pub layout: Layout,
}

/// Per-edge quantities of σ_e² = (s σ̂_e)² + τ² precomputed at construction, so that the
/// hot loop of [`Model::logp_grad_with`] needs no logarithm of σ_e² and no division by it.
#[derive(Debug, Clone)]
pub enum EdgeScale {
    /// σ_e² = c · b_e with b_e fixed per edge: c = 1 and b_e = σ_e² when s and τ are both
    /// fixed; c = s² and b_e = σ̂_e² when τ is fixed at 0 and s is learnt (the `robust`
    /// default).
    Precomputed {
        /// 1/b_e per edge, s²/km².
        inv_b: Vec<f64>,
        /// Σ_e ln b_e (b_e in km²/s²).
        sum_ln_b: f64,
        /// Whether c = s² (s learnt) or 1.
        learnt_scale: bool,
    },
    /// τ learnt, or fixed at a non-zero value with s learnt: σ_e² evaluated per edge.
    General,
}

/// Σ ln x_k for x_k ≥ 1, as the logarithm of running products: one logarithm per hundreds
/// of factors instead of one per factor (the Student-t edges' ln(1 + q) in the sampler's hot
/// loop; a product grows past 10¹⁰⁰ after ~10³ typical factors 1 + q ≈ 1.25). The product is flushed into the sum before it can overflow; the relative
/// rounding of a product of n factors is ~n·10⁻¹⁶, so the sum is exact to ~10⁻¹³ per flush.
#[derive(Debug, Clone, Copy)]
struct LnProduct {
    prod: f64,
    sum: f64,
}

impl Default for LnProduct {
    fn default() -> Self {
        LnProduct {
            prod: 1.0,
            sum: 0.0,
        }
    }
}

impl LnProduct {
    /// Adds ln x (x ≥ 1, finite).
    #[inline]
    fn push(&mut self, x: f64) {
        self.prod *= x;
        if self.prod > 1e100 {
            self.sum += self.prod.ln();
            self.prod = 1.0;
        }
    }

    /// Σ ln x.
    fn total(self) -> f64 {
        self.sum + self.prod.ln()
    }
}

/// A hyperparameter's name, its index in θ, and the transforms θ → value and value → θ.
pub type HyperSlot = (&'static str, usize, fn(f64) -> f64, fn(f64) -> f64);

/// Where [`Model::precomputed_edges`] accumulates: the log density, its gradient in w, in
/// ln s, and in the modulation's γ (per group) and β (last entry).
struct PrecomputedSums<'a> {
    lp: &'a mut f64,
    gw: &'a mut [f64],
    g_ls: &'a mut f64,
    g_mod: &'a mut [f64; N_GROUPS + 1],
}

/// Reusable work buffers of [`Model::logp_grad_with`] (one per chain or thread), so that
/// repeated evaluations allocate nothing.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    v: Vec<f64>,
    w: Vec<f64>,
    gw: Vec<f64>,
    gv: Vec<f64>,
}

/// Derivatives of a hyperprior in u = ln x: returns (log p(u), d/du, −d²/du²).
fn hyper_prior(p: HyperPrior, u: f64) -> (f64, f64, f64) {
    match p {
        HyperPrior::Fixed { .. } => (0.0, 0.0, 0.0),
        HyperPrior::Lognormal { mu, sigma } => {
            let s2 = sigma * sigma;
            (-0.5 * (u - mu) * (u - mu) / s2, -(u - mu) / s2, 1.0 / s2)
        }
        HyperPrior::Halfnormal { scale } => {
            let e = (2.0 * u).exp() / (scale * scale);
            (-0.5 * e + u, -e + 1.0, 2.0 * e)
        }
    }
}

/// Replaces each edge's σ_local² by (k σ_local² + ν₀ σ_pred²)/(k + ν₀) (k = bins passed
/// − 1, σ_pred² = a² (S/N_a⁻² + S/N_b⁻²), a² the median of σ_local²/(S/N_a⁻² + S/N_b⁻²));
/// see [`ErrorModel::sigma_prior_dof`]. Edges with an unknown S/N keep their σ_local.
fn shrink_local_sigma(edges: &mut [ModelEdge], graph: &Graph, active: &[usize], nu0: f64) {
    if nu0 <= 0.0 {
        return;
    }
    let g2 = |e: &ModelEdge| {
        let (sa, sb) = (graph.nodes[active[e.a]].snr, graph.nodes[active[e.b]].snr);
        if sa.is_finite() && sa > 0.0 && sb.is_finite() && sb > 0.0 {
            1.0 / (sa * sa) + 1.0 / (sb * sb)
        } else {
            f64::NAN
        }
    };
    let mut ratio: Vec<f64> = edges
        .iter()
        .map(|e| e.sl2 / g2(e))
        .filter(|r| r.is_finite())
        .collect();
    if ratio.is_empty() {
        return;
    }
    ratio.sort_by(f64::total_cmp);
    let a2 = ratio[ratio.len() / 2];
    for e in edges.iter_mut() {
        let g = g2(e);
        if g.is_finite() {
            let k = (graph.edges[e.graph_edge].n_bins_pass as f64 - 1.0).max(0.0);
            e.sl2 = (k * e.sl2 + nu0 * a2 * g) / (k + nu0);
        }
    }
}

/// ξ's sd per unit of its scale: 1 (Gaussian), sqrt(ν/(ν−2)) (Student-t, ν > 2; 1 for
/// ν ≤ 2, whose variance is infinite).
fn k_nu(lik: Likelihood) -> f64 {
    match lik {
        Likelihood::StudentT { nu } if nu > 2.0 => (nu / (nu - 2.0)).sqrt(),
        _ => 1.0,
    }
}

/// A starting value of a hyperparameter: the fixed value, or the prior's median.
fn hyper_init(p: HyperPrior) -> f64 {
    match p {
        HyperPrior::Fixed { value } => value,
        HyperPrior::Lognormal { mu, .. } => mu.exp(),
        HyperPrior::Halfnormal { scale } => 0.6745 * scale,
    }
}

impl Model {
    /// Binds `spec` to `graph`. Nodes not connected to the reference are left out.
    pub fn new(spec: &ModelSpec, graph: &Graph) -> Result<Model> {
        graph.validate(Path::new("graph"))?;
        let n = graph.nodes.len();
        let conn = graph.connected_to_reference();
        let mut node_to_active = vec![None; n];
        let mut active = Vec::new();
        for i in 0..n {
            if conn[i] {
                node_to_active[i] = Some(active.len());
                active.push(i);
            }
        }
        let m = active.len();
        if m < 2 {
            return Err(Error::data(
                "no spaxel is connected to the reference by a usable pair estimate",
            ));
        }
        let ref_active = node_to_active[graph.reference].expect("reference is connected to itself");
        let mut edges = Vec::new();
        for (k, e) in graph.edges.iter().enumerate() {
            if e.usable(n) {
                if let (Some(a), Some(b)) = (node_to_active[e.a], node_to_active[e.b]) {
                    edges.push(ModelEdge {
                        a,
                        b,
                        d: e.dv_kms,
                        sl2: e.sigma_kms * e.sigma_kms,
                        graph_edge: k,
                    });
                }
            }
        }
        shrink_local_sigma(&mut edges, graph, &active, spec.error_model.sigma_prior_dof);
        if spec.error_model.error_of_mean {
            for e in edges.iter_mut() {
                e.sl2 /= (graph.edges[e.graph_edge].n_bins_pass as f64).max(1.0);
            }
        }
        // A scrambled order (a fixed multiplicative hash of the graph index): the graph lists
        // edges by kind (e.g. all spaxel-centre edges together), so in graph order consecutive
        // edges share a node and the gradient's scatter-adds queue on one address.
        edges.sort_by_key(|e| (e.graph_edge as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        // Shared-noise unit sd per node.
        let mut share_sum = vec![0.0; m];
        let mut share_n = vec![0usize; m];
        let modulated = spec.error_model.modulation.any();
        let mut share_a = Vec::new();
        let inv2 = |snr: f64| {
            if snr.is_finite() && snr > 0.0 {
                1.0 / (snr * snr)
            } else {
                f64::NAN
            }
        };
        for e in &edges {
            let (ia, ib) = (
                inv2(graph.nodes[active[e.a]].snr),
                inv2(graph.nodes[active[e.b]].snr),
            );
            let qa = if ia.is_finite() && ib.is_finite() {
                ia / (ia + ib)
            } else {
                0.5
            };
            if modulated {
                share_a.push(qa);
            }
            share_sum[e.a] += qa * e.sl2;
            share_sum[e.b] += (1.0 - qa) * e.sl2;
            share_n[e.a] += 1;
            share_n[e.b] += 1;
        }
        let k_nu = k_nu(spec.likelihood);
        let omega_base2: Vec<f64> = (0..m)
            .map(|k| {
                if share_n[k] == 0 {
                    0.0
                } else {
                    k_nu * k_nu * share_sum[k] / share_n[k] as f64
                }
            })
            .collect();
        let (car_pairs, car_rank) = if spec.smoothness.enabled {
            let pos: Vec<(f64, f64)> = active
                .iter()
                .map(|&i| (graph.nodes[i].x, graph.nodes[i].y))
                .collect();
            let (p, k) = smooth::neighbour_pairs(&pos, spec.smoothness.radius_spaxels);
            (p, (m - k) as f64)
        } else {
            (Vec::new(), 0.0)
        };
        let mut dim = 0;
        let vel: Vec<Option<usize>> = (0..m)
            .map(|k| {
                if k == ref_active {
                    None
                } else {
                    dim += 1;
                    Some(dim - 1)
                }
            })
            .collect();
        let zeta = if spec.smoothness.enabled && spec.shared_noise.any() {
            dim += m;
            Some(dim - m)
        } else {
            None
        };
        let mut next = |learnt: bool| {
            if learnt {
                dim += 1;
                Some(dim - 1)
            } else {
                None
            }
        };
        let log_s = next(!matches!(spec.error_model.scale, HyperPrior::Fixed { .. }));
        let log_tau = next(!matches!(
            spec.error_model.floor_kms,
            HyperPrior::Fixed { .. }
        ));
        let cov = if modulated {
            EdgeCovariates {
                group: edges
                    .iter()
                    .map(|e| modulation::group(graph.edges[e.graph_edge].kind))
                    .collect(),
                x: edges
                    .iter()
                    .map(|e| {
                        modulation::snr_covariate(
                            graph.nodes[active[e.a]].snr,
                            graph.nodes[active[e.b]].snr,
                        )
                    })
                    .collect(),
            }
        } else {
            EdgeCovariates::default()
        };
        let log_lambda = next(spec.smoothness.enabled);
        let md = spec.error_model.modulation;
        let log_ratio = next(md.by_kind);
        for _ in 1..N_GROUPS - 1 {
            next(md.by_kind);
        }
        let snr_slope = next(md.by_snr);
        let precomputed = |b: Vec<f64>, learnt_scale: bool| EdgeScale::Precomputed {
            sum_ln_b: b.iter().map(|x| x.ln()).sum(),
            inv_b: b.iter().map(|x| 1.0 / x).collect(),
            learnt_scale,
        };
        let edge_scale = match (spec.error_model.scale, spec.error_model.floor_kms) {
            (HyperPrior::Fixed { value: sv }, HyperPrior::Fixed { value: tv }) => precomputed(
                edges.iter().map(|e| sv * sv * e.sl2 + tv * tv).collect(),
                false,
            ),
            (_, HyperPrior::Fixed { value: tv }) if tv == 0.0 => {
                precomputed(edges.iter().map(|e| e.sl2).collect(), true)
            }
            _ => EdgeScale::General,
        };
        let ell = spec.shared_noise.correlation_length_spaxels.spaxels();
        let field = (ell > 0.0 && !spec.smoothness.enabled && spec.shared_noise.any()).then(|| {
            let pos: Vec<(f64, f64)> = active
                .iter()
                .map(|&i| (graph.nodes[i].x, graph.nodes[i].y))
                .collect();
            field::CoherentField::new(&pos, ell)
        });
        Ok(Model {
            edge_scale,
            field,
            cov,
            share_a,
            spec: spec.clone(),
            n_nodes: n,
            active,
            node_to_active,
            ref_active,
            edges,
            omega_base2,
            car_pairs,
            car_rank,
            layout: Layout {
                vel,
                zeta,
                log_s,
                log_tau,
                log_ratio,
                snr_slope,
                log_lambda,
                dim,
            },
        })
    }

    /// Dimension of θ.
    pub fn dim(&self) -> usize {
        self.layout.dim
    }

    /// Whether the η are drawn after sampling (no spatial prior, φ > 0).
    pub fn eta_posthoc(&self) -> bool {
        self.layout.zeta.is_none() && self.spec.shared_noise.any()
    }

    /// ℓ of the coherent field of the η drawn after sampling, spaxels (0 when they are
    /// independent or not drawn after sampling).
    pub fn eta_correlation_length(&self) -> f64 {
        match self.field {
            Some(_) => self.spec.shared_noise.correlation_length_spaxels.spaxels(),
            None => 0.0,
        }
    }

    /// ω_k, the sd of active node k's shared offset η_k at scale s (km/s), and dω_k/d ln s:
    /// ω_k² = (s c_k)² + σ_sys², c_k² = k_ν² φ/(1 − φ) σ̃_k² (see the module header).
    pub fn omega(&self, k: usize, s: f64) -> (f64, f64) {
        let sn = &self.spec.shared_noise;
        let c2 = sn.fraction / (1.0 - sn.fraction) * self.omega_base2[k] * s * s;
        let w2 = c2 + sn.sys_kms * sn.sys_kms;
        if w2 <= 0.0 {
            return (0.0, 0.0);
        }
        let w = w2.sqrt();
        (w, c2 / w)
    }

    /// (s, τ) at θ.
    pub fn scale_floor(&self, theta: &[f64]) -> (f64, f64) {
        let s = match self.layout.log_s {
            Some(i) => theta[i].exp(),
            None => hyper_init(self.spec.error_model.scale),
        };
        let t = match self.layout.log_tau {
            Some(i) => theta[i].exp(),
            None => hyper_init(self.spec.error_model.floor_kms),
        };
        (s, t)
    }

    /// θ from an initial map (km/s per graph node, NaN allowed: then 0) and the hyperpriors'
    /// medians (λ from the map's neighbour differences).
    pub fn initial_theta(&self, v_init: &[f64]) -> Vec<f64> {
        let mut th = vec![0.0; self.dim()];
        let vref = v_init
            .get(self.active[self.ref_active])
            .copied()
            .filter(|v| v.is_finite())
            .unwrap_or(0.0);
        for (k, slot) in self.layout.vel.iter().enumerate() {
            if let Some(i) = slot {
                let v = v_init.get(self.active[k]).copied().unwrap_or(f64::NAN);
                th[*i] = if v.is_finite() { v - vref } else { 0.0 };
            }
        }
        if let Some(i) = self.layout.log_s {
            th[i] = hyper_init(self.spec.error_model.scale).ln();
        }
        if let Some(i) = self.layout.log_tau {
            th[i] = hyper_init(self.spec.error_model.floor_kms).max(1e-3).ln();
        }
        if let Some(i) = self.layout.log_lambda {
            let mut ss = 0.0;
            for &(a, b) in &self.car_pairs {
                let va = self.layout.vel[a].map_or(0.0, |j| th[j]);
                let vb = self.layout.vel[b].map_or(0.0, |j| th[j]);
                ss += (va - vb).powi(2);
            }
            let msd = (ss / self.car_pairs.len().max(1) as f64).max(1.0);
            th[i] = -msd.ln();
        }
        th
    }

    /// Log posterior density (up to a constant) at θ; writes ∂/∂θ into `grad`.
    pub fn logp_grad(&self, theta: &[f64], grad: &mut [f64]) -> f64 {
        self.logp_grad_with(theta, grad, &mut Scratch::default())
    }

    /// [`Model::logp_grad`] with caller-owned work buffers (the sampler's hot path).
    pub fn logp_grad_with(&self, theta: &[f64], grad: &mut [f64], sc: &mut Scratch) -> f64 {
        let m = self.active.len();
        let l = &self.layout;
        grad.iter_mut().for_each(|g| *g = 0.0);
        let (s, tau) = self.scale_floor(theta);
        let Scratch { v, w, gw, gv } = sc;
        v.clear();
        v.extend(l.vel.iter().map(|i| i.map_or(0.0, |i| theta[i])));
        let w: &[f64] = match l.zeta {
            Some(z0) => {
                w.clear();
                w.extend((0..m).map(|k| v[k] + self.omega(k, s).0 * theta[z0 + k]));
                &w[..]
            }
            None => &v[..],
        };
        gw.clear();
        gw.resize(m, 0.0);
        let (mut g_ls, mut g_lt) = (0.0, 0.0);
        // ∂ℓ/∂γ_g per group (index 0 unused) and ∂ℓ/∂β (last).
        let mut g_mod = [0.0f64; N_GROUPS + 1];
        let modulation = self.modulation_params(theta);
        let mut lp = 0.0;
        let tau2 = tau * tau;
        let s2 = s * s;
        match (&self.edge_scale, self.spec.likelihood) {
            // σ_e² = c b_e (c = s² if s is learnt, else 1): ∂ℓ/∂ln s = 2 c b_e ∂ℓ/∂σ_e², which
            // is (r²/σ_e² − 1) for a Gaussian and ((ν+1) q/(1+q) − 1), q = r²/(ν σ_e²), for a
            // Student-t edge (used only when s is learnt).
            (
                EdgeScale::Precomputed {
                    inv_b,
                    sum_ln_b,
                    learnt_scale,
                },
                lik,
            ) => {
                let c = if *learnt_scale { s2 } else { 1.0 };
                let ic = 1.0 / c;
                lp -= 0.5 * (self.edges.len() as f64 * c.ln() + sum_ln_b);
                let sums = PrecomputedSums {
                    lp: &mut lp,
                    gw,
                    g_ls: &mut g_ls,
                    g_mod: &mut g_mod,
                };
                match modulation {
                    (None, None) => {
                        self.precomputed_edges::<false>(lik, w, inv_b, ic, modulation, sums)
                    }
                    _ => self.precomputed_edges::<true>(lik, w, inv_b, ic, modulation, sums),
                }
            }
            (EdgeScale::General, lik) => {
                for e in &self.edges {
                    let r = e.d - (w[e.b] - w[e.a]);
                    let var = s2 * e.sl2 + tau2;
                    let (ll, dr, dvar) = match lik {
                        Likelihood::Gaussian => gaussian::edge_logp(r, var),
                        Likelihood::StudentT { nu } => robust::edge_logp(r, var, nu),
                    };
                    lp += ll;
                    // r = d − w_b + w_a
                    gw[e.b] -= dr;
                    gw[e.a] += dr;
                    g_ls += dvar * 2.0 * s2 * e.sl2;
                    g_lt += dvar * 2.0 * tau2;
                }
            }
        }
        // v gradient: from w (dw/dv = 1) and the CAR prior.
        let gv: &[f64] = match l.log_lambda {
            Some(ul) => {
                gv.clear();
                gv.extend_from_slice(gw);
                let (lc, du) = smooth::car_logp(v, &self.car_pairs, theta[ul], self.car_rank, gv);
                let c = self.spec.smoothness.sd_prior_scale_kms;
                let e = (-theta[ul]).exp() / (c * c);
                lp += lc - 0.5 * e - 0.5 * theta[ul];
                grad[ul] = du + 0.5 * e - 0.5;
                &gv[..]
            }
            None => &gw[..],
        };
        for k in 0..m {
            if let Some(i) = l.vel[k] {
                grad[i] = gv[k];
            }
        }
        if let Some(z0) = l.zeta {
            for k in 0..m {
                let z = theta[z0 + k];
                lp -= 0.5 * z * z;
                let (c, dc) = self.omega(k, s);
                grad[z0 + k] = gw[k] * c - z;
                g_ls += gw[k] * dc * z;
            }
        }
        if let Some(i) = l.log_s {
            let (lpp, d, _) = hyper_prior(self.spec.error_model.scale, theta[i]);
            lp += lpp;
            grad[i] = g_ls + d;
        }
        if let Some(i) = l.log_tau {
            let (lpp, d, _) = hyper_prior(self.spec.error_model.floor_kms, theta[i]);
            lp += lpp;
            grad[i] = g_lt + d;
        }
        let md = &self.spec.error_model.modulation;
        if let Some(i) = l.log_ratio {
            for g in 1..N_GROUPS {
                let (lpp, d, _) = md.prior(theta[i + g - 1]);
                lp += lpp;
                grad[i + g - 1] = g_mod[g] + d;
            }
        }
        if let Some(i) = l.snr_slope {
            let (lpp, d, _) = md.prior(theta[i]);
            lp += lpp;
            grad[i] = g_mod[N_GROUPS] + d;
        }
        lp
    }

    /// The modulation's log ratios γ_1.. and slope β at θ (`None` where not learnt).
    pub fn modulation_params<'a>(&self, theta: &'a [f64]) -> (Option<&'a [f64]>, Option<f64>) {
        (
            self.layout.log_ratio.map(|i| &theta[i..i + N_GROUPS - 1]),
            self.layout.snr_slope.map(|i| theta[i]),
        )
    }

    /// ln g_e of model edge `k` at θ (0 without modulation).
    pub fn log_g(&self, theta: &[f64], k: usize) -> f64 {
        match self.modulation_params(theta) {
            (None, None) => 0.0,
            (gamma, beta) => self.cov.log_g(k, gamma, beta),
        }
    }

    /// The edge terms of the precomputed-scale likelihood (σ_e² = c b_e g_e², see
    /// [`EdgeScale::Precomputed`]), accumulated into `sums` in edge order. `MOD`: with the
    /// modulation g_e (then ∂ℓ/∂ln σ_e is also summed per group and weighted by x_e);
    /// without it the loop is the unmodulated one, operation for operation.
    #[inline(always)]
    fn precomputed_edges<const MOD: bool>(
        &self,
        lik: Likelihood,
        w: &[f64],
        inv_b: &[f64],
        ic: f64,
        (gamma, beta): (Option<&[f64]>, Option<f64>),
        sums: PrecomputedSums,
    ) {
        let PrecomputedSums {
            lp,
            gw,
            g_ls,
            g_mod,
        } = sums;
        // 1/σ_e² (and ℓ's −ln g_e) of edge k.
        let ivar_of = |k: usize, ib: f64, lp: &mut f64| {
            if MOD {
                let lg = self.cov.log_g(k, gamma, beta);
                *lp -= lg;
                ib * ic * (-2.0 * lg).exp()
            } else {
                ib * ic
            }
        };
        // ∂ℓ_e/∂ln σ_e of edge k, into the group and slope sums.
        let mut add_mod = |k: usize, u: f64| {
            if MOD {
                g_mod[self.cov.group[k] as usize] += u;
                g_mod[N_GROUPS] += u * self.cov.x[k];
            }
        };
        match lik {
            Likelihood::Gaussian => {
                for (k, (e, &ib)) in self.edges.iter().zip(inv_b).enumerate() {
                    let r = e.d - (w[e.b] - w[e.a]);
                    let ivar = ivar_of(k, ib, lp);
                    let q = r * r * ivar;
                    *lp -= 0.5 * q;
                    let dr = -r * ivar;
                    gw[e.b] -= dr;
                    gw[e.a] += dr;
                    *g_ls += q - 1.0;
                    add_mod(k, q - 1.0);
                }
            }
            Likelihood::StudentT { nu } => {
                let mut ln1p = LnProduct::default();
                for (k, (e, &ib)) in self.edges.iter().zip(inv_b).enumerate() {
                    let r = e.d - (w[e.b] - w[e.a]);
                    let ivar = ivar_of(k, ib, lp);
                    let q = r * r * ivar / nu;
                    let h = 1.0 / (1.0 + q);
                    ln1p.push(1.0 + q);
                    let dr = -(nu + 1.0) * r * ivar * h / nu;
                    gw[e.b] -= dr;
                    gw[e.a] += dr;
                    let u = (nu + 1.0) * q * h - 1.0;
                    *g_ls += u;
                    add_mod(k, u);
                }
                *lp -= 0.5 * (nu + 1.0) * ln1p.total();
            }
        }
    }

    /// The expected (Fisher) information at θ, upper triangle, as triplets
    /// `(row, col, value)` with `row ≤ col`, duplicates to be summed. It is positive
    /// semi-definite by construction (the Student-t's observed curvature is not, for edges far
    /// in its tails), exact for the `gaussian` model, and positive definite whenever the
    /// active graph is connected.
    pub fn fisher_triplets(&self, theta: &[f64]) -> Vec<(usize, usize, f64)> {
        let m = self.active.len();
        let l = &self.layout;
        let (s, tau) = self.scale_floor(theta);
        let (s2, tau2) = (s * s, tau * tau);
        let mut t: Vec<(usize, usize, f64)> =
            Vec::with_capacity(self.edges.len() * 12 + self.dim());
        let push = |t: &mut Vec<(usize, usize, f64)>, i: usize, j: usize, v: f64| {
            if v != 0.0 {
                t.push((i.min(j), i.max(j), v));
            }
        };
        let zeta = |k: usize| l.zeta.map_or(0.0, |z0| theta[z0 + k]);
        let mut hyp_diag = [0.0f64; 3];
        let modulation = self.modulation_params(theta);
        let modulated = !matches!(modulation, (None, None));
        // Fisher information of (ln s, γ_1.., β) (modulation only; τ is then fixed at 0):
        // ∂ln σ_e/∂ = (1, [group = g], x_e), so I_jk = Σ_e i_e d_ej d_ek with i_e the
        // information of ln σ_e, ivar (2 var)².
        let nm = N_GROUPS + 1;
        let mut mod_info = vec![0.0f64; if modulated { nm * nm } else { 0 }];
        for (k, e) in self.edges.iter().enumerate() {
            let g2 = if modulated {
                (2.0 * self.cov.log_g(k, modulation.0, modulation.1)).exp()
            } else {
                1.0
            };
            let var = s2 * e.sl2 * g2 + tau2;
            let (iloc, ivar) = match self.spec.likelihood {
                Likelihood::Gaussian => gaussian::edge_fisher(var),
                Likelihood::StudentT { nu } => robust::edge_fisher(var, nu),
            };
            // Jacobian of the location μ = w_b − w_a.
            let mut jl: [(usize, f64); 5] = [(usize::MAX, 0.0); 5];
            let mut nj = 0;
            if let Some(i) = l.vel[e.b] {
                jl[nj] = (i, 1.0);
                nj += 1;
            }
            if let Some(i) = l.vel[e.a] {
                jl[nj] = (i, -1.0);
                nj += 1;
            }
            if let Some(z0) = l.zeta {
                let ((ob, dob), (oa, doa)) = (self.omega(e.b, s), self.omega(e.a, s));
                jl[nj] = (z0 + e.b, ob);
                nj += 1;
                jl[nj] = (z0 + e.a, -oa);
                nj += 1;
                if let Some(ls) = l.log_s {
                    jl[nj] = (ls, dob * zeta(e.b) - doa * zeta(e.a));
                    nj += 1;
                }
            }
            for p in 0..nj {
                for q in p..nj {
                    let v = iloc * jl[p].1 * jl[q].1;
                    push(&mut t, jl[p].0, jl[q].0, v);
                }
            }
            if modulated {
                let ie = ivar * (2.0 * var) * (2.0 * var);
                let mut d = [0.0f64; N_GROUPS + 1];
                d[0] = 1.0;
                let g = self.cov.group[k] as usize;
                if g > 0 {
                    d[g] = 1.0;
                }
                d[N_GROUPS] = self.cov.x[k];
                for p in 0..nm {
                    for q in 0..nm {
                        mod_info[p * nm + q] += ie * d[p] * d[q];
                    }
                }
                continue;
            }
            // Variance Jacobian over (ln s, ln τ).
            let gs = 2.0 * s2 * e.sl2;
            let gt = 2.0 * tau2;
            if l.log_s.is_some() {
                hyp_diag[0] += ivar * gs * gs;
            }
            if l.log_tau.is_some() {
                hyp_diag[1] += ivar * gt * gt;
            }
            if l.log_s.is_some() && l.log_tau.is_some() {
                hyp_diag[2] += ivar * gs * gt;
            }
        }
        if modulated {
            // Parameter index of each row of mod_info (ln s, γ_1.., β), where learnt.
            let mut idx: [Option<usize>; N_GROUPS + 1] = [None; N_GROUPS + 1];
            idx[0] = l.log_s;
            for g in 1..N_GROUPS {
                idx[g] = l.log_ratio.map(|i| i + g - 1);
            }
            idx[N_GROUPS] = l.snr_slope;
            let md = &self.spec.error_model.modulation;
            for p in 0..nm {
                let Some(i) = idx[p] else { continue };
                let prior = if p == 0 {
                    hyper_prior(self.spec.error_model.scale, theta[i]).2
                } else {
                    md.prior(theta[i]).2
                };
                push(&mut t, i, i, mod_info[p * nm + p] + prior);
                for q in p + 1..nm {
                    if let Some(j) = idx[q] {
                        push(&mut t, i, j, mod_info[p * nm + q]);
                    }
                }
            }
        } else if let Some(i) = l.log_s {
            hyp_diag[0] += hyper_prior(self.spec.error_model.scale, theta[i]).2;
            push(&mut t, i, i, hyp_diag[0]);
        }
        if let Some(i) = l.log_tau {
            hyp_diag[1] += hyper_prior(self.spec.error_model.floor_kms, theta[i]).2;
            push(&mut t, i, i, hyp_diag[1]);
        }
        if let (Some(i), Some(j)) = (l.log_s, l.log_tau) {
            push(&mut t, i, j, hyp_diag[2]);
        }
        if let Some(z0) = l.zeta {
            for k in 0..m {
                push(&mut t, z0 + k, z0 + k, 1.0);
            }
        }
        if let Some(ul) = l.log_lambda {
            let lam = theta[ul].exp();
            for &(a, b) in &self.car_pairs {
                match (l.vel[a], l.vel[b]) {
                    (Some(i), Some(j)) => {
                        push(&mut t, i, i, lam);
                        push(&mut t, j, j, lam);
                        push(&mut t, i, j, -lam);
                    }
                    (Some(i), None) | (None, Some(i)) => push(&mut t, i, i, lam),
                    (None, None) => {}
                }
            }
            let c = self.spec.smoothness.sd_prior_scale_kms;
            push(
                &mut t,
                ul,
                ul,
                0.5 * self.car_rank + 0.5 * (-theta[ul]).exp() / (c * c),
            );
        }
        t
    }

    /// Velocity of every graph node at θ (km/s; NaN for masked nodes). `xi`, if given, holds
    /// one standard normal per active node for the η drawn after sampling (see
    /// [`Model::eta_posthoc`]); without it the map is w (the η's mean, 0).
    pub fn node_velocities(&self, theta: &[f64], xi: Option<&[f64]>) -> Vec<f64> {
        let mut out = vec![f64::NAN; self.n_nodes];
        let om = match (xi, self.eta_posthoc()) {
            (Some(_), true) => self.omegas(theta),
            _ => Vec::new(),
        };
        let xref = xi.map_or(0.0, |x| {
            om.get(self.ref_active)
                .map_or(0.0, |o| x[self.ref_active] * o)
        });
        for (k, &node) in self.active.iter().enumerate() {
            let mut v = self.layout.vel[k].map_or(0.0, |i| theta[i]);
            if let (Some(x), true) = (xi, self.eta_posthoc()) {
                if k != self.ref_active {
                    v += -x[k] * om[k] + xref;
                }
            }
            out[node] = v;
        }
        out
    }

    /// One draw of the unit field ψ of the η drawn after sampling (η_k = ω_k ψ_k), one value
    /// per active node: independent standard normals, or the coherent field of
    /// `shared_noise.correlation_length_spaxels`.
    pub fn posthoc_unit(&self, rng: &mut impl rand::Rng) -> Vec<f64> {
        use rand_distr::{Distribution, StandardNormal};
        match &self.field {
            Some(f) => f.draw(rng),
            None => (0..self.active.len())
                .map(|_| StandardNormal.sample(rng))
                .collect(),
        }
    }

    /// Correlation of ψ between active nodes `a` and `b` (0 for independent η).
    pub fn posthoc_correlation(&self, a: usize, b: usize) -> f64 {
        match &self.field {
            Some(f) if a != b => f.correlation(a, b),
            Some(_) => 1.0,
            None => f64::from(u8::from(a == b)),
        }
    }

    /// ω of every active node at θ (km/s; see [`Model::omega`]). With the modulation each
    /// edge enters its nodes' σ̃² at its modulated variance σ̂_e² g_e².
    pub fn omegas(&self, theta: &[f64]) -> Vec<f64> {
        let (s, _) = self.scale_floor(theta);
        let m = self.active.len();
        if self.share_a.is_empty() {
            return (0..m).map(|k| self.omega(k, s).0).collect();
        }
        let (mut sum, mut n) = (vec![0.0; m], vec![0usize; m]);
        for (k, e) in self.edges.iter().enumerate() {
            let v = e.sl2 * (2.0 * self.log_g(theta, k)).exp();
            let qa = self.share_a[k];
            sum[e.a] += qa * v;
            sum[e.b] += (1.0 - qa) * v;
            n[e.a] += 1;
            n[e.b] += 1;
        }
        let sn = &self.spec.shared_noise;
        let kn2 = k_nu(self.spec.likelihood).powi(2);
        (0..m)
            .map(|k| {
                let base2 = if n[k] == 0 {
                    0.0
                } else {
                    kn2 * sum[k] / n[k] as f64
                };
                let c2 = sn.fraction / (1.0 - sn.fraction) * base2 * s * s;
                (c2 + sn.sys_kms * sn.sys_kms).sqrt()
            })
            .collect()
    }

    /// Names and constrained values of the hyperparameters at θ (`scale` s, `floor_kms` τ,
    /// `car_sd_kms` σ_car = λ^{−1/2}, the modulation's `scale_ratio_*` exp(γ_g) and
    /// `scale_snr_slope` β); only learnt ones.
    pub fn hyper_values(&self, theta: &[f64]) -> Vec<(&'static str, f64)> {
        self.hyper_slots()
            .into_iter()
            .map(|(name, i, f, _)| (name, f(theta[i])))
            .collect()
    }

    /// Parameter index and transforms of each hyperparameter: (name, index, f, f⁻¹) with the
    /// constrained value f(θ_index) and θ_index = f⁻¹(value).
    pub fn hyper_slots(&self) -> Vec<HyperSlot> {
        let mut out: Vec<HyperSlot> = Vec::new();
        if let Some(i) = self.layout.log_s {
            out.push(("scale", i, f64::exp, f64::ln));
        }
        if let Some(i) = self.layout.log_tau {
            out.push(("floor_kms", i, f64::exp, f64::ln));
        }
        if let Some(i) = self.layout.log_lambda {
            out.push((
                "car_sd_kms",
                i,
                |u: f64| (-0.5 * u).exp(),
                |x: f64| -2.0 * x.ln(),
            ));
        }
        if let Some(i) = self.layout.log_ratio {
            for (g, name) in modulation::RATIO_NAMES.iter().enumerate() {
                out.push((*name, i + g, f64::exp, f64::ln));
            }
        }
        if let Some(i) = self.layout.snr_slope {
            out.push((modulation::SLOPE_NAME, i, |u: f64| u, |x: f64| x));
        }
        out
    }

    /// Edge scale σ_e (km/s) of model edge `k` (index into [`Model::edges`]) at θ.
    pub fn edge_sigma(&self, theta: &[f64], k: usize) -> f64 {
        let (s, tau) = self.scale_floor(theta);
        let e = &self.edges[k];
        let g2 = if self.share_a.is_empty() {
            1.0
        } else {
            (2.0 * self.log_g(theta, k)).exp()
        };
        (s * s * e.sl2 * g2 + tau * tau).sqrt()
    }
}
