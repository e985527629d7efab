//! The local stage on a cube: selection → redshift (for the line mask) → reference →
//! anchors and patches → one smoothing per spaxel → pair estimates → velocities by vector
//! addition.
//!
//! Spectra are prepared (smoothed) once and dropped as soon as their pair estimate is made,
//! so only the reference and the anchors are held: memory stays at the cube plus a few
//! spectra per thread whatever the number of spaxels.

use super::anchors::{assign_patches, ray_candidates, ray_direction, Anchor, AnchorConfig, RAYS};
use super::geometry::{moments, Moments};
use super::kinematics::{fit_kinematic_pa, Field, KinematicFit};
use super::network::{self, Link, NetworkConfig, NetworkSolution};
use super::noise::CubeNoise;
use super::reference::{choose_reference, DEFAULT_SEARCH_RADIUS};
use super::{vector_add, Technique};
use crate::cube::select::{select, Selection, SelectionConfig};
use crate::cube::Cube;
use crate::progress::Progress;
use crate::smooth::SmoothConfig;
use crate::spectrum::crlb::{shift_information, spatial_crlb_kms, CrlbConfig};
use crate::spectrum::lines::{LineMask, LineMaskConfig};
use crate::xcorr::redshift::{measure_cz, RedshiftConfig};
use crate::xcorr::{
    attach_held_out, estimate_pair_shared, PairConfig, PairEstimate, Prepared, Preparer,
};
use crate::{Error, Result};
use rayon::prelude::*;
use std::time::Instant;

/// Everything that controls a local map. Each field documents its unit and default.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct MapConfig {
    /// Centre or anchors. Default: anchors.
    pub technique: Technique,
    /// The smoother (kind, Δ, N_it, s). Default: the paper's iterative smoothing.
    pub smooth: SmoothConfig,
    /// The pairwise estimator (bins, search range, criterion scale c). Default: the paper's.
    pub pair: PairConfig,
    /// Which spaxels are used. Default: ≥ 3780/4563 of the pixels good.
    pub selection: SelectionConfig,
    /// Redshift z of the galaxy, for the emission-line mask (dimensionless). Default: the
    /// file's own (e.g. a mock's or the DAP test spectra's Z), otherwise measured from the
    /// reference spectrum against the bundled old-population MaStar template.
    pub redshift: Option<f64>,
    /// Mask gas emission lines and sky lines (`--no-line-mask` turns it off). Default true.
    pub line_mask: bool,
    /// What the line mask covers and how wide. Default: gas ± 450 km/s, sky ± 4 Å.
    pub mask: LineMaskConfig,
    /// The reference spaxel `(x, y)`. Default: the highest-S/N spaxel within
    /// `reference_radius` of the footprint centre.
    pub reference: Option<(usize, usize)>,
    /// Search radius for the automatic reference, spaxels. Default 5.
    pub reference_radius: f64,
    /// Anchor placement (PA, radii). Used by the anchors technique only.
    pub anchors: AnchorConfig,
    /// How the anchors' velocities follow from their links (all links between anchors, or
    /// the paper's direct reference → anchor estimate). Used by the anchors technique only.
    pub network: NetworkConfig,
    /// The per-spaxel precision limit (`VEL_CRLB`): slope-fit width and spatial averaging.
    pub crlb: CrlbConfig,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            technique: Technique::Anchors,
            smooth: SmoothConfig::default(),
            pair: PairConfig::default(),
            selection: SelectionConfig::default(),
            redshift: None,
            line_mask: true,
            mask: LineMaskConfig::default(),
            reference: None,
            reference_radius: DEFAULT_SEARCH_RADIUS,
            anchors: AnchorConfig::default(),
            network: NetworkConfig::default(),
            crlb: CrlbConfig::default(),
        }
    }
}

/// The role of a pair in a map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PairKind {
    /// Reference → spaxel (centre technique, and the centre patch of the anchors technique).
    RefSpaxel,
    /// Reference → anchor.
    RefAnchor,
    /// Anchor → a spaxel of its patch.
    AnchorSpaxel,
    /// Reference → a candidate anchor that was not chosen (automatic placement).
    AnchorCandidate,
    /// Between two outer anchors (the anchor network, [`super::network`]).
    AnchorAnchor,
}

impl PairKind {
    /// The name used in `pairs.csv`.
    pub fn name(&self) -> &'static str {
        match self {
            PairKind::RefSpaxel => "ref-spaxel",
            PairKind::RefAnchor => "ref-anchor",
            PairKind::AnchorSpaxel => "anchor-spaxel",
            PairKind::AnchorCandidate => "anchor-candidate",
            PairKind::AnchorAnchor => "anchor-anchor",
        }
    }
}

/// One pair estimate of the map: `a`, `b` are indices into [`LocalMap::spaxels`], and the
/// estimate is of v_b − v_a.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PairRecord {
    pub a: usize,
    pub b: usize,
    pub kind: PairKind,
    pub estimate: PairEstimate,
}

/// The local result for one selected spaxel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SpaxelResult {
    /// Flat spaxel index in the cube, and its grid position.
    pub index: usize,
    pub x: usize,
    pub y: usize,
    /// DER_SNR.
    pub snr: f64,
    /// Velocity relative to the reference spaxel, km/s; NaN unless `fit`.
    pub v_kms: f64,
    /// Its 1σ uncertainty, km/s (propagated through the vector addition); NaN unless `fit`.
    pub sigma_kms: f64,
    /// Bins passing in this spaxel's own pair (against its anchor or the reference).
    pub n_bins_pass: usize,
    /// That pair's c_min: the smallest criterion scale at which two bins pass.
    pub c_min: f64,
    /// Index into [`LocalMap::anchors`] of the anchor whose patch holds the spaxel (0 =
    /// the reference; always 0 for the centre technique).
    pub patch: usize,
    /// The spaxel has a velocity: its own pair is fit, and so is its anchor's.
    pub fit: bool,
    /// The spaxel's own pair was fit but its anchor's pair to the reference was not.
    pub anchor_failed: bool,
    /// Some bin's correlation peaked at the edge of the search range.
    pub at_edge: bool,
    /// The Cramér-Rao bound of this spaxel's own velocity, km/s ([`crate::spectrum::crlb`]):
    /// what a fit against its noiseless spectrum could reach (∞ when not measurable).
    pub crlb_kms: f64,
    /// σ² − σ_ref² and its 1σ error, km²/s²: the LOSVD's broadening relative to the
    /// reference spaxel's, from the spaxel's own pair's `dsigma2_kms2` ([`crate::xcorr::PairEstimate`])
    /// plus, in an anchor's patch, the anchor's own (its direct reference → anchor pair;
    /// differences of σ² add, errors in quadrature). (0, 0) at the reference; `None` unless
    /// measured along the whole chain (an `Option`, not NaN, so that a result equals itself).
    pub dsigma2_kms2: Option<(f64, f64)>,
}

/// Wall-clock time of each stage, seconds.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct MapTimings {
    pub select_s: f64,
    pub redshift_s: f64,
    pub anchors_s: f64,
    pub pairs_s: f64,
    pub total_s: f64,
}

/// Where the anchors' position angle came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PaSource {
    /// `--pa`.
    Given,
    /// The white-light image's second moments.
    Light,
    /// The first-pass velocity field ([`super::kinematics`]).
    Kinematic,
    /// The centre technique places no anchors.
    NotNeeded,
}

/// Where the redshift of the line mask came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RedshiftSource {
    Given,
    Header,
    Measured,
    /// The line mask is off, so no redshift was needed.
    NotNeeded,
}

/// A local velocity map.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LocalMap {
    pub config: MapConfig,
    pub nx: usize,
    pub ny: usize,
    /// The selected spaxels and their results.
    pub spaxels: Vec<SpaxelResult>,
    /// Index into `spaxels` of the reference.
    pub reference: usize,
    /// The anchors (the first is the reference); just the reference for the centre technique.
    pub anchors: Vec<Anchor>,
    /// Every pair estimate made.
    pub pairs: Vec<PairRecord>,
    /// The redshift used for the line mask, and where it came from.
    pub redshift: Option<f64>,
    pub redshift_source: RedshiftSource,
    /// The line mask every spectrum was prepared with (needed to prepare more pairs later).
    pub mask: LineMask,
    /// The white-light moments (centre, PA, axis ratio) and the PA actually used, degrees.
    pub moments: Option<Moments>,
    pub pa_deg: Option<f64>,
    /// Where the PA came from.
    pub pa_source: PaSource,
    /// The kinematic PA and centre of the first-pass velocity field, when measured.
    pub kinematic: Option<KinematicFit>,
    /// The selection, with every rejection and its reason.
    #[serde(skip)]
    pub selection: Selection,
    pub timings: MapTimings,
    /// Warnings for the user (an anchor ray with no usable spaxel, ...).
    pub warnings: Vec<String>,
}

impl LocalMap {
    /// Number of spaxels with a velocity.
    pub fn n_fit(&self) -> usize {
        self.spaxels.iter().filter(|s| s.fit).count()
    }
}

/// The bundled template used to measure a redshift when none is known.
pub const REDSHIFT_TEMPLATE: &str = "MaStar-SSP-A09.000-Z+0.00";

/// Build the local velocity map of `cube` with `cfg`, reporting progress to `progress`.
pub fn run_map(cube: &Cube, cfg: &MapConfig, progress: &dyn Progress) -> Result<LocalMap> {
    cfg.smooth.validate()?;
    cfg.pair.validate()?;
    let t0 = Instant::now();
    let selection = select(cube, &cfg.selection)?;
    if selection.spaxels.is_empty() {
        return Err(Error::data(format!(
            "{}: no spaxel passes the selection ({} rejected), so there is nothing to map",
            cube.meta.path,
            selection.rejected.total()
        )));
    }
    let positions: Vec<(usize, usize)> = selection.spaxels.iter().map(|s| (s.x, s.y)).collect();
    let snr: Vec<f64> = selection.spaxels.iter().map(|s| s.snr).collect();
    let reference = choose_reference(&positions, &snr, cfg.reference, cfg.reference_radius)?;
    let select_s = t0.elapsed().as_secs_f64();

    // Redshift for the line mask.
    let t1 = Instant::now();
    let ref_spec = cube.spectrum(selection.spaxels[reference].index);
    let (redshift, redshift_source) = if !cfg.line_mask {
        (cfg.redshift, RedshiftSource::NotNeeded)
    } else if let Some(z) = cfg.redshift {
        (Some(z), RedshiftSource::Given)
    } else if let Some(z) = cube.meta.redshift {
        (Some(z), RedshiftSource::Header)
    } else {
        (
            Some(measure_redshift(&ref_spec, cfg)?),
            RedshiftSource::Measured,
        )
    };
    let mask = match (cfg.line_mask, redshift) {
        (true, Some(z)) => LineMask::with_config(z, &cfg.mask),
        _ => LineMask::none(),
    };
    let redshift_s = t1.elapsed().as_secs_f64();

    // Spectra for velocities only (the first pass), and for the map's pairs: with their
    // held-out versions for the broadening when it is on (a spectrum whose held-out model
    // cannot be smoothed just has no broadening).
    let preparer = Preparer::new(&cube.wave_aa, &cfg.smooth, &mask);
    let prep_v = |node: usize| -> Result<Prepared> {
        preparer.prepare(&cube.spectrum(selection.spaxels[node].index))
    };
    let prep = |node: usize| -> Result<Prepared> {
        let mut p = prep_v(node)?;
        if cfg.pair.broadening {
            let _ = attach_held_out(&mut p, &cfg.smooth);
        }
        Ok(p)
    };
    let ref_prep = prep(reference).map_err(|e| {
        Error::data(format!(
            "the reference spaxel {:?} cannot be used: {e}",
            positions[reference]
        ))
    })?;

    // The noise a pair of spaxels shares, removed from its correlation (`PairConfig::shared_noise`).
    let noise = CubeNoise::new(cube, &cfg.smooth, &cfg.pair)?;
    let mut warnings = Vec::new();
    let mut pairs: Vec<PairRecord> = Vec::new();
    let t2 = Instant::now();
    let white: Vec<(f64, f64, f64)> = selection
        .spaxels
        .par_iter()
        .map(|s| (s.x as f64, s.y as f64, mean_good_flux(cube, s.index)))
        .collect();
    let mom = moments(&white);
    let centre_anchor = Anchor {
        name: "centre".into(),
        node: reference,
        x: positions[reference].0,
        y: positions[reference].1,
        radius: 0.0,
    };
    let mut kinematic = None;
    let mut pa_source = PaSource::NotNeeded;
    let (anchors, anchor_preps, pa_deg) = match cfg.technique {
        Technique::Center => (vec![centre_anchor], Vec::new(), None),
        Technique::Anchors => {
            let pa = match cfg.anchors.pa_deg {
                Some(p) => {
                    pa_source = PaSource::Given;
                    p
                }
                None => {
                    let light = mom.map(|m| m.pa_deg);
                    kinematic = if cfg.anchors.kinematic_pa {
                        first_pass_kinematics(
                            cube, &positions, &snr, reference, &ref_prep, cfg, &noise, &prep_v,
                            progress,
                        )?
                    } else {
                        None
                    };
                    let (pa, src, why) = choose_pa(light, mom.map(|m| m.axis_ratio), kinematic.as_ref(), &cfg.anchors)
                        .ok_or_else(|| Error::data("cannot measure a position angle: the white-light image has no positive flux and the velocity field no rotation; give --pa"))?;
                    pa_source = src;
                    if let Some(w) = why {
                        warnings.push(w);
                    }
                    pa
                }
            };
            let (mut anchors, preps) = place_anchors(
                cube,
                &positions,
                &snr,
                reference,
                &ref_prep,
                pa,
                cfg,
                &noise,
                &prep,
                &mut pairs,
                &mut warnings,
                progress,
            )?;
            anchors.insert(0, centre_anchor);
            (anchors, preps, Some(pa))
        }
    };
    progress.check()?;
    let net = match cfg.technique {
        Technique::Anchors if cfg.network.enabled && anchors.len() > 2 => Some(solve_network(
            &anchors,
            &anchor_preps,
            cfg,
            &noise,
            &mut pairs,
            &mut warnings,
        )),
        _ => None,
    };
    let anchors_s = t2.elapsed().as_secs_f64();

    // Patches and the spaxel pairs.
    let t3 = Instant::now();
    let patch = match cfg.technique {
        Technique::Anchors => assign_patches(&positions, &anchors, cfg.anchors.min_pair_distance),
        Technique::Center => assign_patches(&positions, &anchors, 0.0),
    };
    let anchor_of_node: std::collections::HashMap<usize, usize> = anchors
        .iter()
        .enumerate()
        .map(|(k, a)| (a.node, k))
        .collect();
    // The reference→anchor estimate of each anchor k ≥ 1 (index into `pairs`).
    let anchor_pair: Vec<Option<usize>> = anchors
        .iter()
        .enumerate()
        .map(|(k, a)| {
            if k == 0 {
                None
            } else {
                pairs
                    .iter()
                    .position(|p| p.kind == PairKind::RefAnchor && p.b == a.node)
            }
        })
        .collect();
    let todo: Vec<usize> = (0..positions.len())
        .filter(|n| !anchor_of_node.contains_key(n))
        .collect();
    progress.stage("pairs", todo.len() as u64);
    let estimates: Vec<(usize, PairKind, PairEstimate)> = todo
        .par_iter()
        .map(|&node| {
            let k = patch[node];
            let (a_prep, a_node, kind) = if k == 0 {
                (&ref_prep, reference, PairKind::RefSpaxel)
            } else {
                (
                    &anchor_preps[k - 1],
                    anchors[k].node,
                    PairKind::AnchorSpaxel,
                )
            };
            // Asked to stop: skip the work (the call returns Interrupted below).
            let cancelled = progress.cancelled();
            let est = match (!cancelled).then(|| prep(node)) {
                None => crate::xcorr::combine(Vec::new(), &cfg.pair),
                Some(Ok(p)) => estimate_pair_shared(
                    a_prep,
                    &p,
                    noise.between(positions[a_node], positions[node]),
                    &cfg.pair,
                ),
                // A spectrum too damaged to smooth gives an estimate with no bin.
                Some(Err(_)) => crate::xcorr::combine(Vec::new(), &cfg.pair),
            };
            progress.inc(1);
            (a_node, kind, est)
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    let pairs_s = t3.elapsed().as_secs_f64();

    // The precision limit of every selected spaxel (same usable pixels as the estimator);
    // ln λ and the line mask are the cube's, computed once.
    let ln_wave: Vec<f64> = cube.wave_aa.iter().map(|w| w.ln()).collect();
    let masked = mask.flags(&cube.wave_aa);
    progress.stage("precision limit", selection.spaxels.len() as u64);
    let infos: Vec<_> = selection
        .spaxels
        .par_iter()
        .map(|s| {
            if progress.cancelled() {
                return None;
            }
            let sp = cube.spectrum(s.index);
            let usable: Vec<bool> = sp
                .good
                .iter()
                .zip(&masked)
                .map(|(&g, &m)| g && !m)
                .collect();
            let info = shift_information(&ln_wave, &sp.flux, &sp.ivar, &usable, &cfg.crlb);
            progress.inc(1);
            Some(info)
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    let infos: Vec<_> = infos.into_iter().flatten().collect();
    let fpos: Vec<(f64, f64)> = positions
        .iter()
        .map(|&(x, y)| (x as f64, y as f64))
        .collect();
    let crlb = spatial_crlb_kms(&fpos, &infos, &cfg.crlb);

    // Assemble the per-spaxel results.
    let mut spaxels: Vec<SpaxelResult> = selection
        .spaxels
        .iter()
        .enumerate()
        .map(|(n, s)| SpaxelResult {
            index: s.index,
            x: s.x,
            y: s.y,
            snr: s.snr,
            v_kms: f64::NAN,
            sigma_kms: f64::NAN,
            n_bins_pass: 0,
            c_min: f64::INFINITY,
            patch: patch[n],
            fit: false,
            anchor_failed: false,
            at_edge: false,
            crlb_kms: crlb[n],
            dsigma2_kms2: None,
        })
        .collect();
    {
        let r = &mut spaxels[reference];
        r.v_kms = 0.0;
        r.sigma_kms = 0.0;
        r.n_bins_pass = cfg.pair.n_bins;
        r.c_min = 0.0;
        r.fit = true;
        r.patch = 0;
        r.dsigma2_kms2 = Some((0.0, 0.0));
    }
    for (k, a) in anchors.iter().enumerate().skip(1) {
        let est = &pairs[anchor_pair[k].expect("every placed anchor has its estimate")].estimate;
        let s = &mut spaxels[a.node];
        set_from_estimate(s, est, (0.0, 0.0), true);
        set_broadening(s, est, Some((0.0, 0.0)));
        s.patch = k;
        if let Some(net) = &net {
            // The network's velocity replaces the direct estimate (bins and c_min stay the
            // direct pair's, as the spaxel's own diagnostics).
            let (v, sd) = (net.v_kms[k], net.sigma_kms[k]);
            s.fit = v.is_finite() && sd.is_finite();
            s.v_kms = if s.fit { v } else { f64::NAN };
            s.sigma_kms = if s.fit { sd } else { f64::NAN };
        }
    }
    for (&node, (a_node, kind, est)) in todo.iter().zip(estimates) {
        let (base, base_s2) = match kind {
            PairKind::AnchorSpaxel => {
                let anchor = &spaxels[a_node];
                (
                    (anchor.fit, (anchor.v_kms, anchor.sigma_kms)),
                    anchor.dsigma2_kms2,
                )
            }
            _ => ((true, (0.0, 0.0)), Some((0.0, 0.0))),
        };
        set_from_estimate(&mut spaxels[node], &est, base.1, base.0);
        set_broadening(&mut spaxels[node], &est, base_s2);
        pairs.push(PairRecord {
            a: a_node,
            b: node,
            kind,
            estimate: est,
        });
    }
    let timings = MapTimings {
        select_s,
        redshift_s,
        anchors_s,
        pairs_s,
        total_s: t0.elapsed().as_secs_f64(),
    };
    Ok(LocalMap {
        config: cfg.clone(),
        nx: cube.nx,
        ny: cube.ny,
        spaxels,
        reference,
        anchors,
        pairs,
        redshift,
        redshift_source,
        mask,
        moments: mom,
        pa_deg,
        pa_source,
        kinematic,
        selection,
        timings,
        warnings,
    })
}

/// Spaxels the first pass aims at: enough for the point-symmetry fit's PA and centre (their
/// errors fall as 1/√n; a few hundred points of a rotating disc pin the PA to about a degree),
/// few enough that the first pass costs a tenth of the map or less on a MaNGA cube and a fixed
/// amount on a MUSE one.
pub const FIRST_PASS_SPAXELS: usize = 250;

/// The grid stride of the first pass over `n` eligible spaxels: the largest s ≥ 1 with
/// n / s² ≥ [`FIRST_PASS_SPAXELS`] (every spaxel below 1000; 2 for 1000-2249; 3 for a MaNGA
/// 127-fibre bundle of 2250-3999).
pub fn first_pass_stride(n: usize) -> usize {
    let s = ((n as f64 / FIRST_PASS_SPAXELS as f64).sqrt().floor() as usize).max(1);
    // Guard the float root at exact squares.
    if (s + 1) * (s + 1) * FIRST_PASS_SPAXELS <= n {
        s + 1
    } else if s > 1 && s * s * FIRST_PASS_SPAXELS > n {
        s - 1
    } else {
        s
    }
}

/// The first-pass velocity field for the kinematic PA: the selected spaxels with S/N ≥ the
/// anchors' `min_snr` on every s-th column and row through the reference (s from
/// [`first_pass_stride`]), each against the reference, on a grid coarser by s; its
/// point-symmetry fit (centre free within 3 spaxels, in steps of 0.25 spaxel), scaled back to the cube's grid.
/// `None` when the field cannot be fitted; `Err(Interrupted)` when `progress` asks to stop.
#[allow(clippy::too_many_arguments)]
fn first_pass_kinematics(
    cube: &Cube,
    positions: &[(usize, usize)],
    snr: &[f64],
    reference: usize,
    ref_prep: &Prepared,
    cfg: &MapConfig,
    noise: &CubeNoise,
    prep: &(dyn Fn(usize) -> Result<Prepared> + Sync),
    progress: &dyn Progress,
) -> Result<Option<KinematicFit>> {
    let (rx, ry) = positions[reference];
    let eligible = |n: usize| n != reference && snr[n] >= cfg.anchors.min_snr;
    let s = first_pass_stride((0..positions.len()).filter(|&n| eligible(n)).count());
    // The coarse grid keeps the reference's residue mod s, so the reference is on it.
    let on = |x: usize, y: usize| x % s == rx % s && y % s == ry % s;
    let nodes: Vec<usize> = (0..positions.len())
        .filter(|&n| {
            let (x, y) = positions[n];
            eligible(n) && on(x, y)
        })
        .collect();
    progress.stage("first pass", nodes.len() as u64);
    let est: Vec<(usize, f64)> = nodes
        .par_iter()
        .filter_map(|&n| {
            if progress.cancelled() {
                return None;
            }
            let shared = noise.between(positions[reference], positions[n]);
            let e = prep(n).map(|p| estimate_pair_shared(ref_prep, &p, shared, &cfg.pair));
            progress.inc(1);
            e.ok().filter(|e| e.fit).map(|e| (n, e.dv_kms))
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    // Coarse cell of (x, y) on the grid: (x − rx mod s) / s.
    let (ox, oy) = (rx % s, ry % s);
    let (cnx, cny) = ((cube.nx - ox).div_ceil(s), (cube.ny - oy).div_ceil(s));
    let coarse = |x: usize, y: usize| ((x - ox) / s, (y - oy) / s);
    let mut v = vec![f64::NAN; cnx * cny];
    for (n, dv) in est {
        let (cx, cy) = coarse(positions[n].0, positions[n].1);
        v[cy * cnx + cx] = dv;
    }
    let (c0x, c0y) = coarse(rx, ry);
    v[c0y * cnx + c0x] = 0.0;
    let field = Field {
        nx: cnx,
        ny: cny,
        v_kms: v,
    };
    let Some(fit) = fit_kinematic_pa(
        &field,
        c0x as f64,
        c0y as f64,
        3.0 / s as f64,
        0.25 / s as f64,
    ) else {
        return Ok(None);
    };
    // Back to the cube's grid: x = s cx + rx mod s.
    let back = |c: f64, o: usize| s as f64 * c + o as f64;
    Ok(Some(KinematicFit {
        x0: back(fit.x0, ox),
        y0: back(fit.y0, oy),
        ..fit
    }))
}

/// The anchors' PA from the light (`light`, with its axis ratio) and the kinematics, by the
/// rule of [`AnchorConfig::kinematic_pa`]; with a sentence for the log when they disagree.
fn choose_pa(
    light: Option<f64>,
    axis_ratio: Option<f64>,
    kin: Option<&KinematicFit>,
    a: &AnchorConfig,
) -> Option<(f64, PaSource, Option<String>)> {
    let rotating = kin.filter(|k| k.rotation_snr >= a.min_rotation_snr);
    match (light, rotating) {
        (None, None) => None,
        (None, Some(k)) => Some((k.pa_deg.rem_euclid(180.0), PaSource::Kinematic, None)),
        (Some(l), None) => Some((l, PaSource::Light, None)),
        (Some(l), Some(k)) => {
            let d = (l - k.pa_deg).rem_euclid(180.0);
            let d = d.min(180.0 - d);
            let round = axis_ratio.is_none_or(|q| q >= a.round_axis_ratio);
            if d <= a.pa_agree_deg && !round {
                Some((l, PaSource::Light, None))
            } else {
                let why = if round {
                    format!("the light is round (b/a {:.2}): anchors follow the kinematic PA {:.1}° (light {:.1}°)", axis_ratio.unwrap_or(1.0), k.pa_deg.rem_euclid(180.0), l)
                } else {
                    format!("the kinematic PA {:.1}° differs from the light's {:.1}° by {:.1}°: anchors follow the kinematics", k.pa_deg.rem_euclid(180.0), l, d)
                };
                Some((k.pa_deg.rem_euclid(180.0), PaSource::Kinematic, Some(why)))
            }
        }
    }
}

/// Estimate every link between two outer anchors, push them into `pairs` (kind
/// [`PairKind::AnchorAnchor`]) and solve the anchor network ([`network::solve`]) over those
/// and the reference → anchor estimates already in `pairs`. Rejected links are warned about.
fn solve_network(
    anchors: &[Anchor],
    anchor_preps: &[Prepared],
    cfg: &MapConfig,
    noise: &CubeNoise,
    pairs: &mut Vec<PairRecord>,
    warnings: &mut Vec<String>,
) -> NetworkSolution {
    let m = anchors.len();
    let todo: Vec<(usize, usize)> = (1..m)
        .flat_map(|i| (i + 1..m).map(move |j| (i, j)))
        .collect();
    let ests: Vec<PairEstimate> = todo
        .par_iter()
        .map(|&(i, j)| {
            let shared = noise.between((anchors[i].x, anchors[i].y), (anchors[j].x, anchors[j].y));
            estimate_pair_shared(
                &anchor_preps[i - 1],
                &anchor_preps[j - 1],
                shared,
                &cfg.pair,
            )
        })
        .collect();
    let mut links = Vec::new();
    let mut names = Vec::new();
    for (k, a) in anchors.iter().enumerate().skip(1) {
        if let Some(p) = pairs
            .iter()
            .find(|p| p.kind == PairKind::RefAnchor && p.b == a.node)
        {
            if p.estimate.fit {
                links.push(Link {
                    a: 0,
                    b: k,
                    dv_kms: p.estimate.dv_kms,
                    sigma_kms: p.estimate.sigma_kms,
                    n_bins: p.estimate.n_bins_pass,
                });
                names.push(("centre", a.name.as_str()));
            }
        }
    }
    for (&(i, j), est) in todo.iter().zip(ests) {
        if est.fit {
            links.push(Link {
                a: i,
                b: j,
                dv_kms: est.dv_kms,
                sigma_kms: est.sigma_kms,
                n_bins: est.n_bins_pass,
            });
            names.push((anchors[i].name.as_str(), anchors[j].name.as_str()));
        }
        pairs.push(PairRecord {
            a: anchors[i].node,
            b: anchors[j].node,
            kind: PairKind::AnchorAnchor,
            estimate: est,
        });
    }
    let sol = network::solve(m, &links, &cfg.network);
    for &r in &sol.rejected {
        let l = &links[r];
        warnings.push(format!(
            "anchor link {} → {} ({:+.1} km/s) disagrees with the other paths by {:.1} standard errors; left out of the anchor network",
            names[r].0, names[r].1, l.dv_kms, sol.z[r].abs()
        ));
    }
    sol
}

/// Fill a spaxel's result from its own pair estimate, added to its anchor's velocity `base`
/// (`(v, σ)`, km/s) when `base_fit`.
fn set_from_estimate(s: &mut SpaxelResult, est: &PairEstimate, base: (f64, f64), base_fit: bool) {
    s.n_bins_pass = est.n_bins_pass;
    s.c_min = est.c_min;
    s.at_edge = est.bins.iter().any(|b| b.at_edge_ab || b.at_edge_ba);
    s.anchor_failed = est.fit && !base_fit;
    if est.fit && base_fit {
        let (v, sd) = vector_add(base, (est.dv_kms, est.sigma_kms));
        s.v_kms = v;
        s.sigma_kms = sd;
        s.fit = true;
    }
}

/// Set `s`'s σ² − σ_ref² from its own pair's σ_b² − σ_a² and `base`, the pair's first
/// spaxel's (value, error), km²/s²; `None` when either is missing.
fn set_broadening(s: &mut SpaxelResult, est: &PairEstimate, base: Option<(f64, f64)>) {
    s.dsigma2_kms2 = base
        .map(|b| vector_add(b, (est.dsigma2_kms2, est.dsigma2_err_kms2)))
        .filter(|(v, e)| v.is_finite() && e.is_finite());
}

/// Mean flux over a spaxel's good pixels (its white-light value); 0 when none.
pub fn mean_good_flux(cube: &Cube, index: usize) -> f64 {
    let (f, g) = (cube.flux_of(index), cube.good_of(index));
    let (mut s, mut n) = (0.0, 0usize);
    for (v, ok) in f.iter().zip(g) {
        if *ok && v.is_finite() {
            s += *v as f64;
            n += 1;
        }
    }
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

/// Measure the galaxy's redshift from the reference spectrum against the bundled template.
fn measure_redshift(ref_spec: &crate::Spectrum, cfg: &MapConfig) -> Result<f64> {
    let t = crate::templates::Template::bundled(REDSHIFT_TEMPLATE)?;
    let tpl = crate::Spectrum {
        wave_aa: t.rest_wave_aa.clone(),
        flux: t.flux.clone(),
        ivar: vec![1.0; t.flux.len()],
        good: t.good.clone(),
    };
    let rcfg = RedshiftConfig {
        smooth: cfg.smooth.clone(),
        mask: cfg.mask.clone(),
        ..Default::default()
    };
    let r = measure_cz(ref_spec, &tpl, &rcfg);
    if r.status != "ok" {
        return Err(Error::data(format!(
            "the galaxy's redshift could not be measured from the reference spectrum ({}); give it with --z",
            r.reason
        )));
    }
    Ok(r.cz_kms / crate::consts::C_KMS)
}

/// Place the eight outer anchors; returns them (without the centre) and their prepared
/// spectra, and pushes every reference→candidate estimate made into `pairs`.
#[allow(clippy::too_many_arguments)]
fn place_anchors(
    cube: &Cube,
    positions: &[(usize, usize)],
    snr: &[f64],
    reference: usize,
    ref_prep: &Prepared,
    pa_deg: f64,
    cfg: &MapConfig,
    noise: &CubeNoise,
    prep: &(dyn Fn(usize) -> Result<Prepared> + Sync),
    pairs: &mut Vec<PairRecord>,
    warnings: &mut Vec<String>,
    progress: &dyn Progress,
) -> Result<(Vec<Anchor>, Vec<Prepared>)> {
    let mut node_at = vec![usize::MAX; cube.nspaxels()];
    for (n, &(x, y)) in positions.iter().enumerate() {
        node_at[cube.index(x, y)] = n;
    }
    let lookup = |x: usize, y: usize| {
        let n = node_at[cube.index(x, y)];
        (n != usize::MAX).then_some(n)
    };
    let (x0, y0) = positions[reference];
    let acfg = &cfg.anchors;
    let snr_min = acfg.min_snr.max(acfg.snr_frac * snr[reference]);
    progress.stage("anchors", RAYS.len() as u64);
    // Each ray independently, in parallel; results in ray order.
    let per_ray: Vec<(Option<(Anchor, Prepared)>, Vec<PairRecord>, Option<String>)> = RAYS
        .par_iter()
        .map(|&(name, offset, radius_slot)| {
            let dir = ray_direction(pa_deg, offset);
            let cands = ray_candidates(x0, y0, dir, cube.nx, cube.ny, &lookup);
            let mut records = Vec::new();
            let result = if cands.is_empty() {
                None
            } else if let Some(radii) = acfg.radii {
                // Given radius: the candidate nearest to it.
                let r = radii[radius_slot];
                let &(rr, node) = cands
                    .iter()
                    .min_by(|a, b| (a.0 - r).abs().total_cmp(&(b.0 - r).abs()))
                    .expect("not empty");
                prep(node).ok().map(|p| {
                    let est = estimate_pair_shared(ref_prep, &p, noise.between((x0, y0), positions[node]), &cfg.pair);
                    records.push(PairRecord { a: reference, b: node, kind: PairKind::RefAnchor, estimate: est });
                    (Anchor { name: name.into(), node, x: positions[node].0, y: positions[node].1, radius: rr }, p)
                })
            } else {
                let extent = cands.last().map(|c| c.0).unwrap_or(0.0);
                let anchor = |node: usize, rr: f64| Anchor {
                    name: name.into(),
                    node,
                    x: positions[node].0,
                    y: positions[node].1,
                    radius: rr,
                };
                let mut chosen = None;
                // Fallback when no candidate meets every condition: the farthest fit candidate
                // (its record index, anchor, spectrum).
                let mut fallback: Option<(usize, Anchor, Prepared)> = None;
                for &(rr, node) in cands.iter().rev() {
                    if rr > acfg.max_radius_frac * extent || rr < acfg.min_radius.min(acfg.max_radius_frac * extent).floor() || !(snr[node] >= snr_min) {
                        continue;
                    }
                    let Ok(p) = prep(node) else { continue };
                    let est = estimate_pair_shared(ref_prep, &p, noise.between((x0, y0), positions[node]), &cfg.pair);
                    let all_pass =
                        est.fit && est.n_bins_pass >= acfg.min_bins && est.sigma_kms <= acfg.max_sigma_kms;
                    let fit = est.fit;
                    records.push(PairRecord {
                        a: reference,
                        b: node,
                        kind: if all_pass { PairKind::RefAnchor } else { PairKind::AnchorCandidate },
                        estimate: est,
                    });
                    if all_pass {
                        chosen = Some((anchor(node, rr), p));
                        break;
                    }
                    if fit && fallback.is_none() {
                        fallback = Some((records.len() - 1, anchor(node, rr), p));
                    }
                }
                if chosen.is_none() {
                    if let Some((k, a, p)) = fallback {
                        records[k].kind = PairKind::RefAnchor;
                        chosen = Some((a, p));
                    }
                }
                chosen
            };
            progress.inc(1);
            let warn = match &result {
                None => Some(format!("anchor {name}: no usable spaxel on this ray; its patch goes to the neighbouring anchors")),
                Some((a, _)) => {
                    let fit = records.iter().any(|r| r.b == a.node && r.estimate.fit);
                    (!fit).then(|| format!(
                        "anchor {name} at ({}, {}): its estimate against the reference is not fit; its patch is not mapped",
                        a.x, a.y
                    ))
                }
            };
            (result, records, warn)
        })
        .collect();
    progress.finish_stage();
    let mut anchors = Vec::new();
    let mut preps = Vec::new();
    for (res, records, warn) in per_ray {
        pairs.extend(records);
        if let Some(w) = warn {
            warnings.push(w);
        }
        if let Some((a, p)) = res {
            // Two rays can land on the same spaxel in a tiny footprint: keep the first.
            if a.node != reference && !anchors.iter().any(|b: &Anchor| b.node == a.node) {
                anchors.push(a);
                preps.push(p);
            }
        }
    }
    Ok((anchors, preps))
}

#[cfg(test)]
mod first_pass_tests {
    use super::{first_pass_stride, FIRST_PASS_SPAXELS};

    #[test]
    fn stride_leaves_at_least_the_target_and_is_the_largest_such() {
        for n in [
            0, 1, 249, 250, 999, 1000, 1001, 2249, 2250, 2739, 3999, 4000, 90_000,
        ] {
            let s = first_pass_stride(n);
            assert!(s >= 1);
            if s > 1 {
                assert!(n / (s * s) >= FIRST_PASS_SPAXELS, "n {n} s {s}");
            }
            assert!(
                n < (s + 1) * (s + 1) * FIRST_PASS_SPAXELS,
                "n {n} s {s}: a larger stride fits"
            );
        }
        assert_eq!(first_pass_stride(2739), 3);
        assert_eq!(first_pass_stride(999), 1);
    }
}
