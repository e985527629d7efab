//! The edge graph of the global fit: nodes are spaxels, edges are local pair estimates.
//!
//! An edge `(a, b)` carries the local estimate `dv_kms` of `v_b − v_a` (km/s) and its local
//! uncertainty `sigma_kms`. Cycles in the graph make the vector additions checkable: around
//! any cycle the true differences sum to zero.
//!
//! This module lists which pairs to estimate ([`edge_pairs`], [`edge_pairs_iter`]), holds the
//! estimates ([`Graph`]), reports the graph's structure ([`Graph::report`]: components,
//! masked nodes and why, independent cycles `E − V + C`), and reads and writes edge CSV
//! files so a fit can be rerun from the edges alone ([`Graph::write_csv`], [`Graph::read_csv`]).

use std::collections::{BTreeMap, HashSet};
use std::io::{BufRead, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::cube::correlation::SpatialCorrelation;
use crate::{Error, Result};

/// A node of the graph: one selected spaxel.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// Spaxel column (zero-based, along FITS NAXIS1).
    pub x: f64,
    /// Spaxel row (zero-based, along FITS NAXIS2).
    pub y: f64,
    /// DER_SNR of the spaxel's spectrum (per pixel); `NaN` if unknown. Used to split an
    /// edge's noise between its two spaxels (shared-noise term of the models).
    pub snr: f64,
    /// Patch (index of the nearest anchor) the spaxel belongs to, if any.
    pub patch: Option<usize>,
}

/// Which edge set an edge belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EdgeKind {
    /// Anchor → spaxel of the anchor's patch (the anchors technique's second step).
    SpaxelAnchor,
    /// Centre → anchor (the anchors technique's first step).
    AnchorCentre,
    /// Between two anchors other than the centre.
    AnchorAnchor,
    /// Centre → spaxel (the centre technique).
    SpaxelCentre,
    /// Spaxel → one of its nearest neighbours, within the same patch unless
    /// `EdgeSetConfig::neighbour_across_patches`.
    SpaxelNeighbour,
    /// Any other pair of spaxels of the same patch (the paper's all pairs, 9 (N/9)²).
    WithinPatch,
}

impl EdgeKind {
    /// All kinds, in the order used for reports.
    pub const ALL: [EdgeKind; 6] = [
        EdgeKind::SpaxelAnchor,
        EdgeKind::AnchorCentre,
        EdgeKind::AnchorAnchor,
        EdgeKind::SpaxelCentre,
        EdgeKind::SpaxelNeighbour,
        EdgeKind::WithinPatch,
    ];

    /// The kebab-case name used in CSV files and summaries.
    pub fn name(self) -> &'static str {
        match self {
            EdgeKind::SpaxelAnchor => "spaxel-anchor",
            EdgeKind::AnchorCentre => "anchor-centre",
            EdgeKind::AnchorAnchor => "anchor-anchor",
            EdgeKind::SpaxelCentre => "spaxel-centre",
            EdgeKind::SpaxelNeighbour => "spaxel-neighbour",
            EdgeKind::WithinPatch => "within-patch",
        }
    }

    /// Parses a name written by [`EdgeKind::name`].
    pub fn from_name(s: &str) -> Option<EdgeKind> {
        EdgeKind::ALL.into_iter().find(|k| k.name() == s)
    }
}

/// One local pair estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Edge {
    /// First node (index into [`Graph::nodes`]).
    pub a: usize,
    /// Second node.
    pub b: usize,
    /// Local estimate of `v_b − v_a`, km/s; `NaN` if the pair was not fit.
    pub dv_kms: f64,
    /// Local uncertainty of `dv_kms`, km/s (the spread of the passing bin estimates).
    pub sigma_kms: f64,
    /// Number of the local method's bins that passed the symmetry criterion.
    pub n_bins_pass: u32,
    /// Edge set.
    pub kind: EdgeKind,
}

/// The largest spaxel coordinate an edge file may name, plus one (spaxels per grid side):
/// far beyond any IFU (MUSE has about 320), small enough that a grid of this side fits in
/// memory.
pub const MAX_GRID_SIDE: usize = 10_000;
/// The largest |dv_kms| an edge may carry, km/s: half the speed of light, the widest
/// search range the local estimator accepts (`PairConfig::range_kms`).
pub const MAX_ABS_DV_KMS: f64 = 0.5 * crate::consts::C_KMS;
/// The smallest sigma_kms an edge may carry, km/s (1 m/s, far below any spectrograph's
/// precision; a smaller value would make the likelihood overflow).
pub const MIN_SIGMA_KMS: f64 = 1e-3;

/// Check one edge row's measured values: `dv_kms` and `sigma_kms` are both missing (NaN:
/// not fit) or finite with |dv| ≤ [`MAX_ABS_DV_KMS`] and [`MIN_SIGMA_KMS`] ≤ sigma ≤
/// [`MAX_ABS_DV_KMS`].
fn check_edge_values(dv: f64, sigma: f64) -> std::result::Result<(), String> {
    if dv.is_nan() {
        return Ok(());
    }
    if !(dv.abs() <= MAX_ABS_DV_KMS) {
        return Err(format!(
            "dv_kms = {dv} is not a velocity difference (|dv| must be at most {MAX_ABS_DV_KMS} km/s)"
        ));
    }
    if !(sigma >= MIN_SIGMA_KMS && sigma <= MAX_ABS_DV_KMS) {
        return Err(format!(
            "sigma_kms = {sigma} is not an uncertainty (it must be between {MIN_SIGMA_KMS} and {MAX_ABS_DV_KMS} km/s when dv_kms is given)"
        ));
    }
    Ok(())
}

/// Check a spaxel coordinate read from an edge file: a whole number in [0, MAX_GRID_SIDE).
fn check_coord(v: f64, what: &str) -> std::result::Result<(), String> {
    if !(v >= 0.0 && v < MAX_GRID_SIDE as f64 && v.fract() == 0.0) {
        return Err(format!(
            "{what} = {v} is not a spaxel coordinate (a whole number from 0 to {})",
            MAX_GRID_SIDE - 1
        ));
    }
    Ok(())
}

impl Edge {
    /// Whether the edge can enter a fit: finite `dv_kms`, finite positive `sigma_kms`,
    /// two different valid endpoints.
    pub fn usable(&self, n_nodes: usize) -> bool {
        self.dv_kms.is_finite()
            && self.sigma_kms.is_finite()
            && self.sigma_kms > 0.0
            && self.a != self.b
            && self.a < n_nodes
            && self.b < n_nodes
    }
}

/// Which edge sets to build. Every set can be switched on or off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EdgeSetConfig {
    /// Anchor → spaxel for every spaxel of each anchor's patch. Default on.
    pub spaxel_anchor: bool,
    /// Centre → each other anchor. Default on.
    pub anchor_centre: bool,
    /// Every pair of the anchors other than the centre (and pairs with the centre too when
    /// `anchor_centre` is off, so that "all pairs of the nine" are present). Default on.
    pub anchor_anchor: bool,
    /// Centre → every spaxel, but a bright one closer than `bright_min_distance`. Default on.
    pub spaxel_centre: bool,
    /// Spaxel → its `neighbour_k` nearest spaxels (of the same patch unless
    /// `neighbour_across_patches`). Default on.
    pub spaxel_neighbour: bool,
    /// Let a spaxel's nearest neighbours lie in another anchor's patch. Default false: the
    /// patches then meet only through the reference and the anchors. With it (held out on
    /// seeds 6-10 of the realistic family, docs/global.md "Session 18") the rms below S/N 4
    /// falls by 7-23% on all five configurations and the slow rotator's by 8-17% at every
    /// S/N, but the map's scale shrinks: A against V at S/N ≥ 4 is 4-9 points more negative
    /// (about 6 on realistic-disc with and without h3/h4, whose +3% with the default graph
    /// then goes; tuning seeds).
    pub neighbour_across_patches: bool,
    /// Number of nearest neighbours per spaxel (dimensionless). Default 4: on the square
    /// spaxel grid the four nearest are the 4-connected lattice, each spaxel adds about two
    /// new edges, every spaxel then lies on short cycles (spaxel–neighbour–anchor triangles)
    /// so each spaxel-anchor estimate is checked by cycle closure, and MaNGA's 0.5″ spaxels
    /// are far smaller than its 2.5″ PSF, so farther neighbours add little independent
    /// information at the cost of more pairs. With the other default sets it gives the
    /// ≈10k-edge graph of issue 5 (2647 spaxels, 10190 edges).
    pub neighbour_k: usize,
    /// Smallest centre distance of a neighbour edge, spaxels: the distance at which the noise
    /// correlation falls to 0.11 ([`SpatialCorrelation::independent_distance`], 2.1 L rounded;
    /// [`Self::with_noise_correlation`] sets it from a cube's). Default 4: real IFU cubes
    /// resample fibres onto the grid, so the noise of nearby spaxels is correlated (MaNGA:
    /// ρ(D) = exp(−(D/1.92)²/2), Westfall et al. 2019 §6.2: 0.87 at D = 1, 0.58 at 2, 0.11
    /// at 4), and an edge between spaxels closer than this shares most of its two spectra's
    /// noise: its estimate is pulled towards 0 and its error is not that of independent
    /// spectra. At D ≥ 4 the correlation is ≤ 0.11, and the k = 4 nearest such spaxels are
    /// the four at exactly 4 spaxels along the grid axes (a 4-connected lattice of spacing 4),
    /// which still closes short spaxel–neighbour–anchor cycles. The neighbours of one spaxel
    /// are also at least this far from each other (nearest first, a candidate closer than this
    /// to one already picked is passed over): where the axis spaxels are missing (a patch's
    /// border, a hole) the next nearest at √17 would otherwise be adjacent spaxels such as
    /// (x+4, y−1), (x+4, y), (x+4, y+1), whose shared noise makes their edges one estimate
    /// counted up to three times (issue 11: three such edges, wrong by the same ~500 km/s,
    /// outvoted a spaxel's anchor and centre edges and made its posterior bimodal). 1 = the
    /// nearest spaxels (the graph of issue 5, for cubes with independent noise; distinct
    /// spaxels are always 1 apart, so the second rule is void there). Between two bright
    /// spectra `bright_min_distance` applies instead.
    pub neighbour_min_distance: f64,
    /// Smallest distance of a neighbour or spaxel-centre edge between two spectra that both
    /// reach DER_SNR `bright_snr`, spaxels: where the noise correlation falls to 0.01
    /// ([`SpatialCorrelation::bright_distance`], 3.03 L rounded: 6 for MaNGA's L), which
    /// [`Self::with_noise_correlation`] sets for a cube whose noise is correlated. Default 0,
    /// the value of a cube not known to share noise (paper-2d, whose graphs in `velmap demo`,
    /// `validate --global` and `bench` take their distances from the mock cube's correlation
    /// as `fit` does). Two spectra 4 spaxels apart
    /// still share ρ = 0.11 of their noise, and its pull towards zero shift grows with the
    /// edge's weight: on realistic-disc seed 1 the neighbour edges at D = 4 with S/N ≥ 10
    /// have a slope of 0.76-0.82 against the true differences (0.96 with independent noise),
    /// and the fit's rms at S/N ≥ 20 is 16 km/s against 11 at D ≥ 6. Below `bright_snr` the
    /// pull is kept: there it shrinks noisy edges towards their small true differences and
    /// works as a smoothness prior (the same cube's rms at S/N [2,4) is 28 km/s at D ≥ 4 and
    /// 72 at D ≥ 6; docs/global.md "Session 17"). 0 = no such rule, every pair as a faint
    /// one and the centre edges to every spaxel (the graph before session 17; what
    /// [`Self::with_noise_correlation`] sets for a cube whose noise is not correlated).
    pub bright_min_distance: f64,
    /// DER_SNR (per pixel) from which a spectrum counts as bright for `bright_min_distance`
    /// (dimensionless). Default 10, TUNED on seeds 1-3 of realistic-disc, -young, -round and
    /// -slow (13 of 16 coverage cells in band against 10-12 for 7, 15 and no rule), held out
    /// on seeds 6-10 of all five (docs/global.md "Session 17").
    pub bright_snr: f64,
    /// Every pair within each patch (the paper's 9 (N/9)², ~750k pairs at MaNGA size;
    /// streamed by [`edge_pairs_iter`]). Default off.
    pub within_patch: bool,
    /// Remove the population offset of the bins bluer than 4000 Å rest from every edge, as
    /// measured by the edges' own bins (`crate::technique::population`; docs/method.md "The
    /// population offset removed from the edges"). Default true; false gives the paper's
    /// estimator's edges. Applied where the edges are estimated from spectra (a cube, or a
    /// map directory whose pairs.csv holds the bins); an edge CSV carries no bins and is
    /// fitted as it is. Chosen on seed 1 of realistic-disc and checked on held-out cubes
    /// (docs/method.md): it lowers the fit's rms at S/N ≥ 4 by up to a quarter where the
    /// population changes across the galaxy and by up to half on paper-2d, and costs up to
    /// 1.6 km/s on realistic-round and -slow.
    pub population_offset: bool,
    /// Gaussian σ of the local-linear sky smoothing of that offset, spaxels. Default 3: wider
    /// than the noise-correlation length (MaNGA's 1.92), far narrower than a population
    /// gradient; not tuned (σ = 1.5, 3 and 5 gave corrected centre maps within 4 km/s rms of
    /// each other in every S/N bin of realistic-disc seed 1).
    pub population_smoothing_spaxels: f64,
}

impl Default for EdgeSetConfig {
    fn default() -> Self {
        EdgeSetConfig {
            spaxel_anchor: true,
            anchor_centre: true,
            anchor_anchor: true,
            spaxel_centre: true,
            spaxel_neighbour: true,
            neighbour_across_patches: false,
            neighbour_k: 4,
            neighbour_min_distance: SpatialCorrelation::westfall().independent_distance(),
            bright_min_distance: 0.0,
            bright_snr: 10.0,
            within_patch: false,
            population_offset: true,
            population_smoothing_spaxels: 3.0,
        }
    }
}

impl EdgeSetConfig {
    /// These sets with `neighbour_min_distance` and `bright_min_distance` at the distances
    /// the noise correlation `c` sets (4 and 6 for MaNGA's); no bright-pair rule (0) where
    /// `c` does not say the noise is correlated ([`SpatialCorrelation::correlated`]): no
    /// shared noise is known to pull the edges. With the Westfall default and nothing
    /// measured it gives the defaults.
    pub fn with_noise_correlation(self, c: &SpatialCorrelation) -> Self {
        EdgeSetConfig {
            neighbour_min_distance: c.independent_distance(),
            bright_min_distance: if c.correlated() {
                c.bright_distance()
            } else {
                0.0
            },
            ..self
        }
    }

    /// [`Self::with_noise_correlation`], then each distance that `given` names explicitly
    /// (a user's `--neighbour-min-distance`, `--bright-min-distance`) in place of the cube's.
    pub fn for_cube(self, c: &SpatialCorrelation, given: GivenDistances) -> Self {
        let mut s = self.with_noise_correlation(c);
        if let Some(d) = given.neighbour {
            s.neighbour_min_distance = d;
        }
        if let Some(d) = given.bright {
            s.bright_min_distance = d;
        }
        s
    }

    /// Refuse a `bright_snr` that cannot be used, naming the `option` it came from.
    pub fn check_bright_snr(bright_snr: f64, option: &str) -> crate::Result<()> {
        if bright_snr.is_finite() && bright_snr >= 0.0 {
            Ok(())
        } else {
            Err(crate::Error::config(format!(
                "{option} must be a DER_SNR ≥ 0, got {bright_snr}"
            )))
        }
    }

    /// Whether spectra of DER_SNR `snr_a` and `snr_b` are a bright pair, held to
    /// `bright_min_distance` (the rule on, both at least `bright_snr`; an unknown S/N is not).
    pub fn bright_pair(&self, snr_a: f64, snr_b: f64) -> bool {
        self.bright_min_distance > 0.0 && snr_a >= self.bright_snr && snr_b >= self.bright_snr
    }
}

/// Edge distances a user gave explicitly, spaxels; `None` = from each cube's noise
/// correlation ([`EdgeSetConfig::for_cube`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GivenDistances {
    /// `EdgeSetConfig::neighbour_min_distance`.
    pub neighbour: Option<f64>,
    /// `EdgeSetConfig::bright_min_distance`.
    pub bright: Option<f64>,
}

fn key(a: usize, b: usize) -> (usize, usize) {
    if a < b {
        (a, b)
    } else {
        (b, a)
    }
}

/// The pairs of every enabled edge set except `within_patch`, each pair once (the first set
/// in the order of [`EdgeKind::ALL`] that lists it keeps it), oriented as the local method
/// estimates them: anchor → spaxel, centre → anchor, centre → spaxel, lower → higher index.
///
/// `positions` are the spaxels' (x, y); `snr` their DER_SNR (NaN if unknown); `anchors` the
/// anchor node indices (the centre may be one of them); `centre` the reference node;
/// `patch_of_node[i]` the index into `anchors` of node i's patch.
pub fn base_pairs(
    positions: &[(f64, f64)],
    snr: &[f64],
    anchors: &[usize],
    centre: usize,
    patch_of_node: &[usize],
    cfg: &EdgeSetConfig,
) -> Vec<(usize, usize, EdgeKind)> {
    let n = positions.len();
    let is_anchor: HashSet<usize> = anchors.iter().copied().chain([centre]).collect();
    let mut seen: HashSet<(usize, usize)> = HashSet::new();
    let mut out = Vec::new();
    let mut push = |a: usize, b: usize, kind: EdgeKind, out: &mut Vec<(usize, usize, EdgeKind)>| {
        if a != b && a < n && b < n && seen.insert(key(a, b)) {
            out.push((a, b, kind));
        }
    };
    if cfg.spaxel_anchor {
        for i in 0..n {
            if is_anchor.contains(&i) {
                continue;
            }
            if let Some(&anc) = anchors.get(patch_of_node[i]) {
                push(anc, i, EdgeKind::SpaxelAnchor, &mut out);
            }
        }
    }
    if cfg.anchor_centre {
        for &anc in anchors {
            push(centre, anc, EdgeKind::AnchorCentre, &mut out);
        }
    }
    if cfg.anchor_anchor {
        for (p, &a) in anchors.iter().enumerate() {
            for &b in &anchors[p + 1..] {
                if cfg.anchor_centre && (a == centre || b == centre) {
                    continue;
                }
                let (lo, hi) = if a == centre {
                    (a, b)
                } else if b == centre {
                    (b, a)
                } else {
                    (a.min(b), a.max(b))
                };
                push(lo, hi, EdgeKind::AnchorAnchor, &mut out);
            }
        }
    }
    let snr_of = |i: usize| snr.get(i).copied().unwrap_or(f64::NAN);
    // Two spaxels at least `d` apart (with a little slack so that exactly `d` counts).
    let apart = |i: usize, j: usize, d: f64| {
        (positions[i].0 - positions[j].0).powi(2) + (positions[i].1 - positions[j].1).powi(2)
            >= d.max(0.0).powi(2) - 1e-9
    };
    // A bright pair must be `bright_min_distance` apart.
    let bright_ok = |i: usize, j: usize| {
        !cfg.bright_pair(snr_of(i), snr_of(j)) || apart(i, j, cfg.bright_min_distance)
    };
    // A neighbour edge also `neighbour_min_distance` apart.
    let far_enough =
        |i: usize, j: usize| apart(i, j, cfg.neighbour_min_distance) && bright_ok(i, j);
    if cfg.spaxel_centre {
        for i in 0..n {
            if !is_anchor.contains(&i) && (centre >= n || bright_ok(centre, i)) {
                push(centre, i, EdgeKind::SpaxelCentre, &mut out);
            }
        }
    }
    if cfg.spaxel_neighbour && cfg.neighbour_k > 0 {
        // Nodes of each patch, then k nearest within the patch by brute force over a grid
        // hash (patches are compact, so a few rings of cells suffice).
        let cell = 1.0f64;
        let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
        for (i, &(x, y)) in positions.iter().enumerate() {
            grid.entry(((x / cell).floor() as i64, (y / cell).floor() as i64))
                .or_default()
                .push(i);
        }
        let ring0 = (cfg.neighbour_min_distance.max(1.0).ceil() as i64).max(1);
        let mut picked: Vec<usize> = Vec::with_capacity(cfg.neighbour_k);
        for i in 0..n {
            let (xi, yi) = positions[i];
            let (cx, cy) = ((xi / cell).floor() as i64, (yi / cell).floor() as i64);
            let mut cand: Vec<(f64, usize)> = Vec::new();
            let mut ring = ring0;
            loop {
                cand.clear();
                for gx in cx - ring..=cx + ring {
                    for gy in cy - ring..=cy + ring {
                        if let Some(v) = grid.get(&(gx, gy)) {
                            for &j in v {
                                if j != i
                                    && (cfg.neighbour_across_patches
                                        || patch_of_node[j] == patch_of_node[i])
                                    && far_enough(i, j)
                                {
                                    let d2 = (positions[j].0 - xi).powi(2)
                                        + (positions[j].1 - yi).powi(2);
                                    cand.push((d2, j));
                                }
                            }
                        }
                    }
                }
                // Candidates within `ring` cells are complete up to distance `ring`: pick
                // from those, nearest first, each at least the minimum distance from the
                // ones already picked (so that the neighbours' noise is independent of each
                // other's too, not only of spaxel i's).
                cand.sort_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
                let reach = (ring as f64 * cell).powi(2);
                picked.clear();
                for &(d2, j) in &cand {
                    if picked.len() == cfg.neighbour_k || (d2 > reach && ring <= 64) {
                        break;
                    }
                    if picked.iter().all(|&q| far_enough(j, q)) {
                        picked.push(j);
                    }
                }
                if picked.len() >= cfg.neighbour_k || ring > 64 {
                    break;
                }
                ring *= 2;
            }
            for &j in &picked {
                let (lo, hi) = key(i, j);
                push(lo, hi, EdgeKind::SpaxelNeighbour, &mut out);
            }
        }
    }
    out
}

/// Every pair `(i, j)`, `i < j`, of nodes in the same patch, lazily: ~750k pairs at MaNGA
/// size are never held at once. Pairs in `exclude` (unordered) are skipped.
pub struct WithinPatchPairs {
    patches: Vec<Vec<usize>>,
    exclude: HashSet<(usize, usize)>,
    p: usize,
    i: usize,
    j: usize,
}

impl WithinPatchPairs {
    /// Pairs within each patch of `patch_of_node`, skipping those in `exclude`.
    pub fn new(patch_of_node: &[usize], exclude: HashSet<(usize, usize)>) -> Self {
        let np = patch_of_node.iter().copied().max().map_or(0, |m| m + 1);
        let mut patches = vec![Vec::new(); np];
        for (i, &p) in patch_of_node.iter().enumerate() {
            patches[p].push(i);
        }
        WithinPatchPairs {
            patches,
            exclude,
            p: 0,
            i: 0,
            j: 1,
        }
    }

    /// Number of pairs (before exclusion): Σ_p N_p (N_p − 1) / 2.
    pub fn total(&self) -> usize {
        self.patches
            .iter()
            .map(|v| v.len() * v.len().saturating_sub(1) / 2)
            .sum()
    }
}

impl Iterator for WithinPatchPairs {
    type Item = (usize, usize, EdgeKind);
    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let patch = self.patches.get(self.p)?;
            if self.i + 1 >= patch.len() {
                self.p += 1;
                self.i = 0;
                self.j = 1;
                continue;
            }
            if self.j >= patch.len() {
                self.i += 1;
                self.j = self.i + 1;
                continue;
            }
            let (a, b) = (patch[self.i], patch[self.j]);
            self.j += 1;
            if !self.exclude.contains(&key(a, b)) {
                return Some((a.min(b), a.max(b), EdgeKind::WithinPatch));
            }
        }
    }
}

/// All pairs to estimate for the enabled edge sets, as a stream: the base sets
/// ([`base_pairs`]) then, if `cfg.within_patch`, every other pair within each patch.
pub fn edge_pairs_iter(
    positions: &[(f64, f64)],
    snr: &[f64],
    anchors: &[usize],
    centre: usize,
    patch_of_node: &[usize],
    cfg: &EdgeSetConfig,
) -> impl Iterator<Item = (usize, usize, EdgeKind)> {
    let base = base_pairs(positions, snr, anchors, centre, patch_of_node, cfg);
    let within = if cfg.within_patch {
        let exclude: HashSet<(usize, usize)> = base.iter().map(|&(a, b, _)| key(a, b)).collect();
        Some(WithinPatchPairs::new(patch_of_node, exclude))
    } else {
        None
    };
    base.into_iter().chain(within.into_iter().flatten())
}

/// All pairs to estimate for the enabled edge sets, collected (see [`edge_pairs_iter`]).
pub fn edge_pairs(
    positions: &[(f64, f64)],
    snr: &[f64],
    anchors: &[usize],
    centre: usize,
    patch_of_node: &[usize],
    cfg: &EdgeSetConfig,
) -> Vec<(usize, usize, EdgeKind)> {
    edge_pairs_iter(positions, snr, anchors, centre, patch_of_node, cfg).collect()
}

/// The graph of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Graph {
    /// The spaxels.
    pub nodes: Vec<Node>,
    /// The pair estimates (unusable ones are kept and reported, not fit).
    pub edges: Vec<Edge>,
    /// The reference node: the gauge v_ref = 0.
    pub reference: usize,
}

/// A node left out of the fit, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaskedNode {
    /// Node index.
    pub node: usize,
    /// One-line reason.
    pub reason: String,
}

/// Structure of a graph (usable edges only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphReport {
    /// Number of nodes.
    pub n_nodes: usize,
    /// Number of edges, usable or not.
    pub n_edges: usize,
    /// Number of usable edges (finite estimate, positive σ).
    pub n_usable_edges: usize,
    /// Usable edges by kind (kebab-case names).
    pub edges_by_kind: BTreeMap<String, usize>,
    /// Connected components over usable edges (isolated nodes count as components).
    pub n_components: usize,
    /// Size of the reference node's component.
    pub reference_component_size: usize,
    /// Number of independent cycles, E − V + C (usable edges, all nodes).
    pub n_independent_cycles: usize,
    /// Nodes not connected to the reference, with the reason; they are masked in the fit.
    pub masked: Vec<MaskedNode>,
}

impl Graph {
    /// The subgraph of the nodes within `radius` spaxels (centre distance) of the reference,
    /// with every edge between them, renumbered in the original order: a small graph with the
    /// structure and the edge errors of a real one (for SBC and cached test data).
    pub fn within_radius(&self, radius: f64) -> Graph {
        let r = self.nodes[self.reference];
        let mut new_of = vec![usize::MAX; self.nodes.len()];
        let mut nodes = Vec::new();
        for (i, n) in self.nodes.iter().enumerate() {
            if (n.x - r.x).hypot(n.y - r.y) <= radius {
                new_of[i] = nodes.len();
                nodes.push(*n);
            }
        }
        let edges = self
            .edges
            .iter()
            .filter(|e| {
                e.a < new_of.len()
                    && e.b < new_of.len()
                    && new_of[e.a] != usize::MAX
                    && new_of[e.b] != usize::MAX
            })
            .map(|e| Edge {
                a: new_of[e.a],
                b: new_of[e.b],
                ..*e
            })
            .collect();
        Graph {
            nodes,
            edges,
            reference: new_of[self.reference],
        }
    }

    /// Component label of every node over usable edges (union–find).
    pub fn components(&self) -> Vec<usize> {
        let n = self.nodes.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut i: usize) -> usize {
            while p[i] != i {
                p[i] = p[p[i]];
                i = p[i];
            }
            i
        }
        for e in self.edges.iter().filter(|e| e.usable(n)) {
            let (ra, rb) = (find(&mut parent, e.a), find(&mut parent, e.b));
            if ra != rb {
                parent[ra.max(rb)] = ra.min(rb);
            }
        }
        (0..n).map(|i| find(&mut parent, i)).collect()
    }

    /// Whether each node is connected to the reference through usable edges.
    pub fn connected_to_reference(&self) -> Vec<bool> {
        let comp = self.components();
        let r = comp.get(self.reference).copied();
        comp.iter().map(|&c| Some(c) == r).collect()
    }

    /// The graph's structure and the nodes that cannot be fit.
    pub fn report(&self) -> GraphReport {
        let n = self.nodes.len();
        let comp = self.components();
        let mut degree = vec![0usize; n];
        let mut by_kind = BTreeMap::new();
        let mut n_usable = 0;
        for e in self.edges.iter().filter(|e| e.usable(n)) {
            n_usable += 1;
            degree[e.a] += 1;
            degree[e.b] += 1;
            *by_kind.entry(e.kind.name().to_string()).or_insert(0) += 1;
        }
        let mut sizes: BTreeMap<usize, usize> = BTreeMap::new();
        for &c in &comp {
            *sizes.entry(c).or_insert(0) += 1;
        }
        let n_components = sizes.len();
        let rc = comp.get(self.reference).copied();
        let reference_component_size = rc.and_then(|c| sizes.get(&c).copied()).unwrap_or(0);
        let masked = (0..n)
            .filter(|&i| Some(comp[i]) != rc)
            .map(|i| MaskedNode {
                node: i,
                reason: if degree[i] == 0 {
                    "no usable pair estimate".to_string()
                } else {
                    format!(
                        "not connected to the reference spaxel (in a separate group of {} spaxels)",
                        sizes[&comp[i]]
                    )
                },
            })
            .collect();
        GraphReport {
            n_nodes: n,
            n_edges: self.edges.len(),
            n_usable_edges: n_usable,
            edges_by_kind: by_kind,
            n_components,
            reference_component_size,
            n_independent_cycles: (n_usable + n_components).saturating_sub(n),
            masked,
        }
    }

    /// Checks indices and the reference; an error names `what` (a file or "graph").
    pub fn validate(&self, what: &Path) -> Result<()> {
        if self.nodes.is_empty() {
            return Err(Error::input(what, "the graph has no nodes"));
        }
        if self.reference >= self.nodes.len() {
            return Err(Error::input(
                what,
                format!(
                    "reference node {} is out of range (0..{})",
                    self.reference,
                    self.nodes.len()
                ),
            ));
        }
        if let Some(e) = self
            .edges
            .iter()
            .find(|e| e.a >= self.nodes.len() || e.b >= self.nodes.len())
        {
            return Err(Error::input(
                what,
                format!(
                    "edge ({}, {}) names a node beyond the {} nodes",
                    e.a,
                    e.b,
                    self.nodes.len()
                ),
            ));
        }
        Ok(())
    }

    /// Check that every node lies on the `nx × ny` grid of the map it came from (`what`
    /// names the file the nodes were read from).
    pub fn check_grid(&self, what: &Path, nx: usize, ny: usize) -> Result<()> {
        for n in &self.nodes {
            if n.x.is_finite()
                && n.y.is_finite()
                && !(n.x >= 0.0 && n.y >= 0.0 && n.x < nx as f64 && n.y < ny as f64)
            {
                return Err(Error::input(
                    what,
                    format!(
                        "names spaxel ({}, {}), outside the {nx} × {ny} grid of its map",
                        n.x, n.y
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Writes the graph as one self-contained CSV file: comment lines
    /// `# velmap-edges v1`, `# reference=R`, `# n_nodes=N`, then a header and one row per
    /// edge with both endpoints' attributes:
    /// `a,b,dv_kms,sigma_kms,n_bins_pass,kind,ax,ay,bx,by,a_snr,b_snr,a_patch,b_patch`
    /// (patch −1 = none). `pandas.read_csv(path, comment="#")` reads it.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let f = std::fs::File::create(path).map_err(|e| Error::output(path, e.to_string()))?;
        let mut w = std::io::BufWriter::new(f);
        let io = |e: std::io::Error| Error::output(path, e.to_string());
        writeln!(w, "# velmap-edges v1").map_err(io)?;
        writeln!(w, "# reference={}", self.reference).map_err(io)?;
        writeln!(w, "# n_nodes={}", self.nodes.len()).map_err(io)?;
        writeln!(
            w,
            "a,b,dv_kms,sigma_kms,n_bins_pass,kind,ax,ay,bx,by,a_snr,b_snr,a_patch,b_patch"
        )
        .map_err(io)?;
        let pid = |p: Option<usize>| p.map_or(-1i64, |p| p as i64);
        for e in &self.edges {
            let (na, nb) = (&self.nodes[e.a], &self.nodes[e.b]);
            writeln!(
                w,
                "{},{},{:e},{:e},{},{},{},{},{},{},{:e},{:e},{},{}",
                e.a,
                e.b,
                e.dv_kms,
                e.sigma_kms,
                e.n_bins_pass,
                e.kind.name(),
                na.x,
                na.y,
                nb.x,
                nb.y,
                na.snr,
                nb.snr,
                pid(na.patch),
                pid(nb.patch)
            )
            .map_err(io)?;
        }
        w.flush().map_err(io)
    }

    /// Reads a CSV file written by [`Graph::write_csv`]. Nodes that appear in no edge get
    /// NaN positions and are masked in a fit.
    pub fn read_csv(path: &Path) -> Result<Graph> {
        let f = std::fs::File::open(path)
            .map_err(|e| Error::input(path, format!("cannot open: {e}")))?;
        let r = std::io::BufReader::new(f);
        let mut reference: Option<usize> = None;
        let mut n_nodes: Option<usize> = None;
        let mut header_seen = false;
        let mut nodes: Vec<Option<Node>> = Vec::new();
        let mut edges = Vec::new();
        for (lineno, line) in r.lines().enumerate() {
            let line = line.map_err(|e| Error::input(path, format!("cannot read: {e}")))?;
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            if let Some(c) = line.strip_prefix('#') {
                let c = c.trim();
                if let Some(v) = c.strip_prefix("reference=") {
                    reference = Some(v.trim().parse().map_err(|_| {
                        Error::input(
                            path,
                            format!("line {}: bad reference index {v:?}", lineno + 1),
                        )
                    })?);
                } else if let Some(v) = c.strip_prefix("n_nodes=") {
                    let nn: usize = v.trim().parse().map_err(|_| {
                        Error::input(path, format!("line {}: bad node count {v:?}", lineno + 1))
                    })?;
                    if nn > 50_000_000 {
                        return Err(Error::input(
                            path,
                            format!("claims {nn} nodes, more than any IFU cube has"),
                        ));
                    }
                    n_nodes = Some(nn);
                }
                continue;
            }
            if !header_seen {
                if !line.starts_with("a,b,dv_kms,sigma_kms") {
                    return Err(Error::input(
                        path,
                        "is not a velmap edge file (expected the header a,b,dv_kms,sigma_kms,...)",
                    ));
                }
                header_seen = true;
                continue;
            }
            let f: Vec<&str> = line.split(',').collect();
            let bad = |what: &str| Error::input(path, format!("line {}: {what}", lineno + 1));
            if f.len() != 14 {
                return Err(bad(&format!("expected 14 columns, found {}", f.len())));
            }
            let us = |s: &str, what: &str| {
                s.trim()
                    .parse::<usize>()
                    .map_err(|_| bad(&format!("bad {what} {s:?}")))
            };
            let fl = |s: &str, what: &str| {
                let t = s.trim();
                if t.eq_ignore_ascii_case("nan") {
                    Ok(f64::NAN)
                } else {
                    t.parse::<f64>()
                        .map_err(|_| bad(&format!("bad {what} {s:?}")))
                }
            };
            let a = us(f[0], "node index a")?;
            let b = us(f[1], "node index b")?;
            let kind = EdgeKind::from_name(f[5].trim())
                .ok_or_else(|| bad(&format!("unknown edge kind {:?}", f[5])))?;
            let patch = |s: &str| -> Result<Option<usize>> {
                let v: i64 = s
                    .trim()
                    .parse()
                    .map_err(|_| bad(&format!("bad patch {s:?}")))?;
                Ok(if v < 0 { None } else { Some(v as usize) })
            };
            let na = Node {
                x: fl(f[6], "ax")?,
                y: fl(f[7], "ay")?,
                snr: fl(f[10], "a_snr")?,
                patch: patch(f[12])?,
            };
            let nb = Node {
                x: fl(f[8], "bx")?,
                y: fl(f[9], "by")?,
                snr: fl(f[11], "b_snr")?,
                patch: patch(f[13])?,
            };
            let limit = n_nodes.unwrap_or(50_000_000);
            if a >= limit || b >= limit {
                return Err(bad(&format!("node index beyond n_nodes={limit}")));
            }
            for (v, what) in [(na.x, "ax"), (na.y, "ay"), (nb.x, "bx"), (nb.y, "by")] {
                check_coord(v, what).map_err(|m| bad(&m))?;
            }
            let (dv, sigma) = (fl(f[2], "dv_kms")?, fl(f[3], "sigma_kms")?);
            check_edge_values(dv, sigma).map_err(|m| bad(&m))?;
            let need = a.max(b) + 1;
            if nodes.len() < need {
                nodes.resize(need, None);
            }
            nodes[a] = Some(na);
            nodes[b] = Some(nb);
            edges.push(Edge {
                a,
                b,
                dv_kms: dv,
                sigma_kms: sigma,
                n_bins_pass: us(f[4], "n_bins_pass")? as u32,
                kind,
            });
        }
        if !header_seen {
            return Err(Error::input(path, "is empty or has no edge table header"));
        }
        let n = n_nodes.unwrap_or(nodes.len()).max(nodes.len());
        nodes.resize(n, None);
        let nodes = nodes
            .into_iter()
            .map(|n| {
                n.unwrap_or(Node {
                    x: f64::NAN,
                    y: f64::NAN,
                    snr: f64::NAN,
                    patch: None,
                })
            })
            .collect();
        let reference =
            reference.ok_or_else(|| Error::input(path, "has no '# reference=' line"))?;
        let g = Graph {
            nodes,
            edges,
            reference,
        };
        g.validate(path)?;
        Ok(g)
    }

    /// Builds a graph from a `velmap map` output's `pairs.csv` (columns found by name:
    /// `a_x, a_y, b_x, b_y, kind, a_snr, b_snr, dv_kms, sigma_kms, n_bins_pass`; empty
    /// `dv_kms` = not fit). Nodes are the distinct spaxels in order of appearance; the
    /// reference is the first spaxel of the `ref-*` pairs. Kinds map as `ref-spaxel` →
    /// spaxel-centre, `ref-anchor` → anchor-centre, `anchor-spaxel` → spaxel-anchor,
    /// `anchor-candidate` and other anchor pairs → anchor-anchor.
    pub fn read_pairs_csv(path: &Path) -> Result<Graph> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::input(path, format!("cannot read: {e}")))?;
        let mut lines = text
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
        let header: Vec<&str> = lines
            .next()
            .ok_or_else(|| Error::input(path, "is empty"))?
            .split(',')
            .map(str::trim)
            .collect();
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .ok_or_else(|| Error::input(path, format!("has no column {name:?}")))
        };
        let (iax, iay, ibx, iby) = (col("a_x")?, col("a_y")?, col("b_x")?, col("b_y")?);
        let (ikind, iasn, ibsn, idv, isg, inb) = (
            col("kind")?,
            col("a_snr")?,
            col("b_snr")?,
            col("dv_kms")?,
            col("sigma_kms")?,
            col("n_bins_pass")?,
        );
        let mut index: std::collections::HashMap<(i64, i64), usize> = Default::default();
        let mut nodes: Vec<Node> = Vec::new();
        let mut edges = Vec::new();
        let mut reference = None;
        for (ln, line) in lines.enumerate() {
            let f: Vec<&str> = line.split(',').collect();
            let bad = |m: String| Error::input(path, format!("data row {}: {m}", ln + 1));
            if f.len() < header.len() {
                return Err(bad(format!(
                    "expected {} columns, found {}",
                    header.len(),
                    f.len()
                )));
            }
            let int = |i: usize| {
                f[i].trim()
                    .parse::<i64>()
                    .map_err(|_| bad(format!("bad {} {:?}", header[i], f[i])))
            };
            let flt = |i: usize| -> Result<f64> {
                let t = f[i].trim();
                if t.is_empty() || t.eq_ignore_ascii_case("nan") {
                    Ok(f64::NAN)
                } else {
                    t.parse::<f64>()
                        .map_err(|_| bad(format!("bad {} {:?}", header[i], f[i])))
                }
            };
            let mut node = |x: i64, y: i64, snr: f64| -> usize {
                *index.entry((x, y)).or_insert_with(|| {
                    nodes.push(Node {
                        x: x as f64,
                        y: y as f64,
                        snr,
                        patch: None,
                    });
                    nodes.len() - 1
                })
            };
            let xy = |ix: usize, iy: usize| -> Result<(i64, i64)> {
                let (x, y) = (int(ix)?, int(iy)?);
                check_coord(x as f64, header[ix]).map_err(&bad)?;
                check_coord(y as f64, header[iy]).map_err(&bad)?;
                Ok((x, y))
            };
            let ((ax, ay), (bx, by)) = (xy(iax, iay)?, xy(ibx, iby)?);
            let (dv, sigma) = (flt(idv)?, flt(isg)?);
            check_edge_values(dv, sigma).map_err(&bad)?;
            let a = node(ax, ay, flt(iasn)?);
            let b = node(bx, by, flt(ibsn)?);
            let kind_s = f[ikind].trim();
            let kind = match kind_s {
                "ref-spaxel" => EdgeKind::SpaxelCentre,
                "ref-anchor" => EdgeKind::AnchorCentre,
                "anchor-spaxel" => EdgeKind::SpaxelAnchor,
                "spaxel-neighbour" => EdgeKind::SpaxelNeighbour,
                "within-patch" => EdgeKind::WithinPatch,
                _ => EdgeKind::AnchorAnchor,
            };
            if kind_s.starts_with("ref-") && reference.is_none() {
                reference = Some(a);
            }
            let nb = flt(inb)?;
            edges.push(Edge {
                a,
                b,
                dv_kms: dv,
                sigma_kms: sigma,
                n_bins_pass: if nb.is_finite() && nb >= 0.0 {
                    nb as u32
                } else {
                    0
                },
                kind,
            });
        }
        let reference = reference.ok_or_else(|| {
            Error::input(
                path,
                "has no ref-spaxel or ref-anchor pair, so no reference spaxel",
            )
        })?;
        let g = Graph {
            nodes,
            edges,
            reference,
        };
        g.validate(path)?;
        Ok(g)
    }

    /// Scatters per-node `values` onto an `nx × ny` grid (index `y * nx + x`, NaN elsewhere
    /// and for nodes outside the grid).
    pub fn node_grid(&self, values: &[f64], nx: usize, ny: usize) -> Vec<f64> {
        let mut out = vec![f64::NAN; nx * ny];
        for (n, &v) in self.nodes.iter().zip(values) {
            if n.x >= 0.0 && n.y >= 0.0 && (n.x as usize) < nx && (n.y as usize) < ny {
                out[n.y as usize * nx + n.x as usize] = v;
            }
        }
        out
    }
}
