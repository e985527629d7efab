//! Synthetic edge graphs with known true velocities, for tests and measurements of the
//! global fit without running the local stage.
//!
//! The layout is a MaNGA 127-fibre bundle: spaxels of a 0.5″ grid inside a hexagon of
//! circumradius `radius_spaxels` (32 gives ≈2650 spaxels), a thin inclined disc on the
//! paper's rotation curve V(r) = V_c tanh(r/R_t) + s_out r, S/N(r) = S/N(0) e^{−r/r_s}, nine
//! anchors (centre, ±16 spaxels along the major axis, ±8 along the minor axis, ±11 along
//! both diagonals, at radius 32; in proportion for other radii), nearest-anchor patches and the default edge sets of
//! [`EdgeSetConfig`](super::graph::EdgeSetConfig).
//!
//! Edge errors include noise shared by the edges of a spaxel, as the local method produces
//! (DESIGN §6: correlation 0.24–0.49 between edges sharing a low-S/N spaxel): spaxel i has
//! noise scale n_i = `noise_kms_at_snr1` / S/N_i; each spaxel draws a shared offset
//! η_i ~ N(0, φ n_i²), each edge an own error ξ_e ~ N(0, (1 − φ)(n_a² + n_b²)), and
//! dv_e = v_b − v_a + (η_b − η_a) + ξ_e. The reported local σ is the true sd
//! sqrt(n_a² + n_b²) times sqrt(χ²_k / k) (a spread estimated from k bin values) times
//! `sigma_bias`. A fraction of edges can be corrupted by a fixed offset.

use rand::{RngExt, SeedableRng};
use rand_distr::{ChiSquared, Distribution, StandardNormal};

use super::graph::{base_pairs, Edge, EdgeSetConfig, Graph, Node};

/// Settings of a synthetic graph. Defaults give the MaNGA-size graph of the measurements.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct SynthConfig {
    /// Hexagon circumradius, spaxels. Default 32 (≈2650 spaxels).
    pub radius_spaxels: f64,
    /// Asymptotic rotation speed V_c, km/s. Default −170 (the paper's).
    pub vc_kms: f64,
    /// Turnover radius R_t, spaxels. Default 7.5.
    pub rt_spaxels: f64,
    /// Outer slope s_out, km/s per spaxel. Default 0.133.
    pub s_out: f64,
    /// Disc inclination, degrees. Default 60.
    pub inclination_deg: f64,
    /// Position angle of the major axis from +y towards +x, degrees. Default 30.
    pub pa_deg: f64,
    /// S/N at the centre. Default 12.3.
    pub snr0: f64,
    /// Exponential scale length r_s of the S/N profile, spaxels. Default 25 (S/N(0)/3.6 at
    /// the edge of the radius-32 hexagon); scale it with `radius_spaxels` for larger layouts.
    pub snr_scale_spaxels: f64,
    /// Per-spaxel velocity noise at S/N 1, km/s (n_i = this / S/N_i). Default 120.
    pub noise_kms_at_snr1: f64,
    /// Shared fraction φ of a spaxel's noise variance (dimensionless). Default 0.35.
    pub shared_fraction: f64,
    /// Degrees of freedom k of the reported σ's χ² scatter. Default 6.
    pub sigma_dof: f64,
    /// Multiplies the reported σ (dimensionless; < 1 = local σ too small). Default 0.8.
    pub sigma_bias: f64,
    /// Fraction of edges corrupted. Default 0.
    pub corrupt_fraction: f64,
    /// Offset added to corrupted edges, km/s. Default 200.
    pub corrupt_kms: f64,
    /// Edge sets. Default: the default sets with the nearest neighbours
    /// (`neighbour_min_distance` 1, no bright-pair rule), since the synthetic spaxels' noise
    /// is independent.
    pub edges: EdgeSetConfig,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            radius_spaxels: 32.0,
            vc_kms: -170.0,
            rt_spaxels: 7.5,
            s_out: 0.133,
            inclination_deg: 60.0,
            pa_deg: 30.0,
            snr0: 12.3,
            snr_scale_spaxels: 25.0,
            noise_kms_at_snr1: 120.0,
            shared_fraction: 0.35,
            sigma_dof: 6.0,
            sigma_bias: 0.8,
            corrupt_fraction: 0.0,
            corrupt_kms: 200.0,
            edges: EdgeSetConfig {
                neighbour_min_distance: 1.0,
                ..EdgeSetConfig::default()
            },
        }
    }
}

/// A synthetic graph and its truth.
#[derive(Debug, Clone)]
pub struct Synth {
    /// The graph (reference = centre).
    pub graph: Graph,
    /// True velocity of every node relative to the reference, km/s.
    pub v_true: Vec<f64>,
    /// Whether each edge was corrupted.
    pub corrupted: Vec<bool>,
    /// Anchor node indices (centre first).
    pub anchors: Vec<usize>,
}

/// Builds a synthetic graph from `cfg` with the seeded generator `seed`.
pub fn synthetic_graph(cfg: &SynthConfig, seed: u64) -> Synth {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let r = cfg.radius_spaxels;
    let c = r.ceil() + 1.0;
    // Hexagon with flat top/bottom: |y| ≤ r √3/2 and |x|·√3/2 + |y|/2 ≤ r √3/2.
    let h = r * 3f64.sqrt() / 2.0;
    let mut pos = Vec::new();
    let m = (2.0 * c) as i64;
    for iy in 0..=m {
        for ix in 0..=m {
            let (dx, dy) = (ix as f64 - c, iy as f64 - c);
            if dy.abs() <= h && dx.abs() * 3f64.sqrt() / 2.0 + dy.abs() / 2.0 <= h {
                pos.push((ix as f64, iy as f64));
            }
        }
    }
    let (pa, inc) = (cfg.pa_deg.to_radians(), cfg.inclination_deg.to_radians());
    // Major-axis unit vector (from +y towards +x) and minor-axis unit vector.
    let major = (pa.sin(), pa.cos());
    let minor = (pa.cos(), -pa.sin());
    let vel = |x: f64, y: f64| -> (f64, f64) {
        let (dx, dy) = (x - c, y - c);
        let xm = dx * major.0 + dy * major.1;
        let ym = (dx * minor.0 + dy * minor.1) / inc.cos();
        let rr = (xm * xm + ym * ym).sqrt();
        let vrot = cfg.vc_kms * (rr / cfg.rt_spaxels).tanh() + cfg.s_out * rr;
        let cosphi = if rr > 0.0 { xm / rr } else { 0.0 };
        (vrot * inc.sin() * cosphi, rr)
    };
    let nearest = |x: f64, y: f64| -> usize {
        (0..pos.len())
            .min_by(|&i, &j| {
                let di = (pos[i].0 - x).powi(2) + (pos[i].1 - y).powi(2);
                let dj = (pos[j].0 - x).powi(2) + (pos[j].1 - y).powi(2);
                di.total_cmp(&dj)
            })
            .unwrap()
    };
    let centre = nearest(c, c);
    let mut anchors = vec![centre];
    let s45 = std::f64::consts::FRAC_1_SQRT_2;
    // Offsets scale with the bundle: 16, 8 and 11 spaxels at radius 32.
    let (a1, a2, a3) = (0.5 * r, 0.25 * r, 11.0 / 32.0 * r);
    let dirs = [
        (major.0 * a1, major.1 * a1),
        (-major.0 * a1, -major.1 * a1),
        (minor.0 * a2, minor.1 * a2),
        (-minor.0 * a2, -minor.1 * a2),
        (
            (major.0 + minor.0) * s45 * a3,
            (major.1 + minor.1) * s45 * a3,
        ),
        (
            -(major.0 + minor.0) * s45 * a3,
            -(major.1 + minor.1) * s45 * a3,
        ),
        (
            (major.0 - minor.0) * s45 * a3,
            (major.1 - minor.1) * s45 * a3,
        ),
        (
            -(major.0 - minor.0) * s45 * a3,
            -(major.1 - minor.1) * s45 * a3,
        ),
    ];
    for (dx, dy) in dirs {
        anchors.push(nearest(c + dx, c + dy));
    }
    let patch: Vec<usize> = pos
        .iter()
        .map(|&(x, y)| {
            (0..anchors.len())
                .min_by(|&p, &q| {
                    let a = pos[anchors[p]];
                    let b = pos[anchors[q]];
                    let dp = (a.0 - x).powi(2) + (a.1 - y).powi(2);
                    let dq = (b.0 - x).powi(2) + (b.1 - y).powi(2);
                    dp.total_cmp(&dq).then(p.cmp(&q))
                })
                .unwrap()
        })
        .collect();
    let v0 = vel(pos[centre].0, pos[centre].1).0;
    let mut v_true = Vec::with_capacity(pos.len());
    let mut nodes = Vec::with_capacity(pos.len());
    for (i, &(x, y)) in pos.iter().enumerate() {
        let (v, rr) = vel(x, y);
        v_true.push(v - v0);
        nodes.push(Node {
            x,
            y,
            snr: cfg.snr0 * (-rr / cfg.snr_scale_spaxels).exp(),
            patch: Some(patch[i]),
        });
    }
    let noise: Vec<f64> = nodes
        .iter()
        .map(|n| cfg.noise_kms_at_snr1 / n.snr)
        .collect();
    let eta: Vec<f64> = noise
        .iter()
        .map(|&ni| {
            let z: f64 = StandardNormal.sample(&mut rng);
            z * ni * cfg.shared_fraction.sqrt()
        })
        .collect();
    let snr: Vec<f64> = nodes.iter().map(|n| n.snr).collect();
    let pairs = base_pairs(&pos, &snr, &anchors, centre, &patch, &cfg.edges);
    let chi = ChiSquared::new(cfg.sigma_dof).expect("positive dof");
    let mut edges = Vec::with_capacity(pairs.len());
    let mut corrupted = Vec::with_capacity(pairs.len());
    for (a, b, kind) in pairs {
        let sd = (noise[a].powi(2) + noise[b].powi(2)).sqrt();
        let z: f64 = StandardNormal.sample(&mut rng);
        let xi = z * sd * (1.0 - cfg.shared_fraction).sqrt();
        let mut dv = v_true[b] - v_true[a] + eta[b] - eta[a] + xi;
        let bad = rng.random::<f64>() < cfg.corrupt_fraction;
        if bad {
            dv += cfg.corrupt_kms;
        }
        let sigma = sd * (chi.sample(&mut rng) / cfg.sigma_dof).sqrt() * cfg.sigma_bias;
        edges.push(Edge {
            a,
            b,
            dv_kms: dv,
            sigma_kms: sigma,
            n_bins_pass: 4,
            kind,
        });
        corrupted.push(bad);
    }
    Synth {
        graph: Graph {
            nodes,
            edges,
            reference: centre,
        },
        v_true,
        corrupted,
        anchors,
    }
}
