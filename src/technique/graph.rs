//! The local stage for the global fit: the pair estimates of every edge of the graph.
//!
//! The edge sets ([`crate::global::graph::EdgeSetConfig`]) are listed on the nodes and
//! anchors of a local map; an edge the map has already estimated (reference → spaxel,
//! reference → anchor, anchor → spaxel, anchor → anchor) is reused, every other one is
//! estimated here with the map's own smoother, estimator and line mask. Each spectrum is
//! prepared once and shared by all its edges.
//!
//! The map is either in memory ([`build_graph`], after [`crate::technique::run_map`]) or a
//! `velmap map` output directory read back with its cube ([`MapDir`], then
//! [`build_graph_from_dir`]): both give the same graph.

use super::anchors::{assign_patches, Anchor};
use super::map::{LocalMap, MapConfig, PairKind};
use super::noise::CubeNoise;
use super::population::{blue_excess, correct_edges, excess_of_bins, split_obs_aa, BlueExcess};
use crate::cube::select::select;
use crate::cube::Cube;
use crate::global::graph::{edge_pairs, Edge, EdgeKind, EdgeSetConfig, Graph, Node};
use crate::progress::Progress;
use crate::smooth::SmoothConfig;
use crate::spectrum::lines::LineMask;
use crate::xcorr::{
    estimate_pair_shared, BinWeights, PairConfig, PairEstimate, Prepared, Preparer,
};
use crate::{Error, Result};
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The edge of a local-map pair: its kind in the graph.
fn graph_kind(k: PairKind) -> Option<EdgeKind> {
    match k {
        PairKind::RefSpaxel => Some(EdgeKind::SpaxelCentre),
        PairKind::RefAnchor => Some(EdgeKind::AnchorCentre),
        PairKind::AnchorSpaxel => Some(EdgeKind::SpaxelAnchor),
        PairKind::AnchorCandidate => None,
        PairKind::AnchorAnchor => Some(EdgeKind::AnchorAnchor),
    }
}

/// What an edge keeps of a pair estimate.
#[derive(Debug, Clone, Copy)]
struct Known {
    dv_kms: f64,
    sigma_kms: f64,
    n_bins_pass: u32,
    fit: bool,
    /// The blue bins' excess over the red ones ([`population`](super::population)).
    blue: Option<BlueExcess>,
}

impl Known {
    /// The estimate `e`, its bins (weighted as `how`) split into blue and red at
    /// `split_obs_aa` (observed, Å).
    fn of(e: &PairEstimate, how: BinWeights, split_obs_aa: f64) -> Self {
        Known {
            dv_kms: e.dv_kms,
            sigma_kms: e.sigma_kms,
            n_bins_pass: e.n_bins_pass as u32,
            fit: e.fit,
            blue: blue_excess(e, how, split_obs_aa),
        }
    }
}

fn edge_of(a: usize, b: usize, kind: EdgeKind, e: Known) -> Edge {
    Edge {
        a,
        b,
        dv_kms: if e.fit { e.dv_kms } else { f64::NAN },
        sigma_kms: if e.fit { e.sigma_kms } else { f64::NAN },
        n_bins_pass: e.n_bins_pass,
        kind,
    }
}

/// The nodes of the graph of `map`: its selected spaxels, in the map's order.
pub fn graph_nodes(map: &LocalMap) -> Vec<Node> {
    map.spaxels
        .iter()
        .map(|s| Node {
            x: s.x as f64,
            y: s.y as f64,
            snr: s.snr,
            patch: Some(s.patch),
        })
        .collect()
}

/// Everything the edge estimation needs of a local map, wherever the map came from.
struct MapEdges<'a> {
    nodes: Vec<Node>,
    /// Flat cube index of each node's spectrum.
    index: Vec<usize>,
    anchors: Vec<usize>,
    reference: usize,
    patch: Vec<usize>,
    /// The map's own estimates, keyed (a, b) for v_b − v_a.
    known: HashMap<(usize, usize), Known>,
    smooth: &'a SmoothConfig,
    pair: &'a PairConfig,
    mask: &'a LineMask,
    /// [`split_obs_aa`] of the map.
    split_obs_aa: f64,
}

/// Estimate every edge of the sets `sets` on the nodes and anchors of `map` (computed
/// from `cube`), reusing the map's own estimates.
pub fn build_graph(
    cube: &Cube,
    map: &LocalMap,
    sets: &EdgeSetConfig,
    progress: &dyn Progress,
) -> Result<Graph> {
    let split = split_obs_aa(map.redshift);
    let mut known = HashMap::new();
    for p in &map.pairs {
        if graph_kind(p.kind).is_some() {
            known.insert(
                (p.a, p.b),
                Known::of(&p.estimate, map.config.pair.bin_weights, split),
            );
        }
    }
    let src = MapEdges {
        nodes: graph_nodes(map),
        index: map.spaxels.iter().map(|s| s.index).collect(),
        anchors: map.anchors.iter().map(|a| a.node).collect(),
        reference: map.reference,
        patch: map.spaxels.iter().map(|s| s.patch).collect(),
        known,
        smooth: &map.config.smooth,
        pair: &map.config.pair,
        mask: &map.mask,
        split_obs_aa: split,
    };
    estimate_edges(cube, &src, sets, progress)
}

fn estimate_edges(
    cube: &Cube,
    src: &MapEdges,
    sets: &EdgeSetConfig,
    progress: &dyn Progress,
) -> Result<Graph> {
    let nodes = &src.nodes;
    let positions: Vec<(f64, f64)> = nodes.iter().map(|n| (n.x, n.y)).collect();
    let snr: Vec<f64> = nodes.iter().map(|n| n.snr).collect();
    let wanted = edge_pairs(
        &positions,
        &snr,
        &src.anchors,
        src.reference,
        &src.patch,
        sets,
    );
    let known = &src.known;
    let missing: Vec<usize> = (0..wanted.len())
        .filter(|&i| {
            let (a, b, _) = wanted[i];
            !known.contains_key(&(a, b)) && !known.contains_key(&(b, a))
        })
        .collect();
    // Prepare each spectrum a missing edge needs, once.
    let mut need = vec![false; nodes.len()];
    for &i in &missing {
        need[wanted[i].0] = true;
        need[wanted[i].1] = true;
    }
    let need: Vec<usize> = (0..nodes.len()).filter(|&n| need[n]).collect();
    progress.stage("smooth", need.len() as u64);
    let preparer = Preparer::new(&cube.wave_aa, src.smooth, src.mask);
    let prepared: Vec<(usize, Option<Prepared>)> = need
        .par_iter()
        .map(|&n| {
            if progress.cancelled() {
                return (n, None);
            }
            let p = preparer.prepare(&cube.spectrum(src.index[n])).ok();
            progress.inc(1);
            (n, p)
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    let prepared: HashMap<usize, Prepared> = prepared
        .into_iter()
        .filter_map(|(n, p)| p.map(|p| (n, p)))
        .collect();

    let noise = CubeNoise::new(cube, src.smooth, src.pair)?;
    progress.stage("edges", missing.len() as u64);
    let new: Vec<(usize, Known)> = missing
        .par_iter()
        .map(|&i| {
            let (a, b, _) = wanted[i];
            let est = match (prepared.get(&a), prepared.get(&b)) {
                _ if progress.cancelled() => crate::xcorr::combine(Vec::new(), src.pair),
                (Some(pa), Some(pb)) => {
                    let (p, q) = (positions[a], positions[b]);
                    let grid = |p: (f64, f64)| (p.0 as usize, p.1 as usize);
                    estimate_pair_shared(pa, pb, noise.between(grid(p), grid(q)), src.pair)
                }
                _ => crate::xcorr::combine(Vec::new(), src.pair),
            };
            progress.inc(1);
            (i, Known::of(&est, src.pair.bin_weights, src.split_obs_aa))
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    let new: HashMap<usize, Known> = new.into_iter().collect();

    let (mut edges, blue): (Vec<Edge>, Vec<Option<BlueExcess>>) = wanted
        .iter()
        .enumerate()
        .map(|(i, &(a, b, kind))| {
            let (a, b, k) = if let Some(&k) = new.get(&i) {
                (a, b, k)
            } else if let Some(&k) = known.get(&(a, b)) {
                (a, b, k)
            } else {
                // Known in the other orientation: v_a − v_b estimated, so flip it.
                (b, a, known[&(b, a)])
            };
            (edge_of(a, b, kind, k), k.blue)
        })
        .unzip();
    if sets.population_offset {
        super::population::check_smoothing(sets.population_smoothing_spaxels)?;
        correct_edges(
            &positions,
            src.reference,
            &mut edges,
            &blue,
            sets.population_smoothing_spaxels,
        );
    }
    Ok(Graph {
        nodes: nodes.clone(),
        edges,
        reference: src.reference,
    })
}

/// A `velmap map` output directory: its settings, anchors and pair estimates
/// (`summary.json`, `pairs.csv`), enough to rebuild the graph of `velmap fit CUBE` from
/// the cube it names without estimating the map's pairs again.
#[derive(Debug, Clone)]
pub struct MapDir {
    /// The directory.
    pub dir: PathBuf,
    /// The cube the map was made from, as found (see [`MapDir::read`]).
    pub cube_path: PathBuf,
    /// The map's settings (`summary.json` → `settings`).
    pub config: MapConfig,
    /// Grid size.
    pub nx: usize,
    /// Grid size.
    pub ny: usize,
    /// Number of selected spaxels.
    pub n_selected: usize,
    /// Redshift used for the line mask, if any.
    pub redshift: Option<f64>,
    /// Position angle used for the anchors, degrees.
    pub pa_deg: Option<f64>,
    /// Anchors as (name, x, y), the centre first.
    pub anchors: Vec<(String, usize, usize, f64)>,
    /// `pairs.csv` rows: (a_x, a_y, b_x, b_y, kind, estimate).
    pairs: Vec<((usize, usize), (usize, usize), PairKind, Known)>,
}

impl MapDir {
    /// Reads `dir/summary.json` and `dir/pairs.csv` and finds the cube named in the summary
    /// (its path as given to `velmap map`, tried from the working directory, then from the
    /// directory that holds `dir`). Refuses, in one sentence naming the file, if any of them
    /// is missing or unreadable.
    pub fn read(dir: &Path) -> Result<MapDir> {
        let summary = dir.join("summary.json");
        let pairs_csv = dir.join("pairs.csv");
        if !summary.exists() || !pairs_csv.exists() {
            return Err(Error::input(
                dir,
                "is a directory without pairs.csv and summary.json: give a `velmap map` output directory, a cube or an edge CSV file",
            ));
        }
        let text = std::fs::read_to_string(&summary)
            .map_err(|e| Error::input(&summary, format!("cannot read: {e}")))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::input(&summary, format!("is not valid JSON: {e}")))?;
        let bad = |m: &str| Error::input(&summary, m.to_string());
        let get = |k: &str| v.get(k).and_then(|x| x.as_u64()).map(|x| x as usize);
        let (Some(nx), Some(ny), Some(n_selected)) = (get("nx"), get("ny"), get("n_selected"))
        else {
            return Err(bad(
                "has no nx, ny and n_selected: is it a velmap map summary?",
            ));
        };
        let config: MapConfig = v
            .get("settings")
            .cloned()
            .map(serde_json::from_value)
            .transpose()
            .map_err(|e| Error::input(&summary, format!("has unreadable settings: {e}")))?
            .ok_or_else(|| bad("has no settings section: is it a velmap map summary?"))?;
        if config.technique != super::Technique::Anchors {
            return Err(bad("is a centre-technique map; the global fit needs the anchors technique: run `velmap fit CUBE --out DIR` on its cube"));
        }
        let given = v
            .get("input")
            .and_then(|i| i.get("path"))
            .and_then(|p| p.as_str())
            .ok_or_else(|| bad("names no input cube (input.path)"))?;
        let given = PathBuf::from(given);
        let parent = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.parent().map(Path::to_path_buf));
        let cube_path = std::iter::once(given.clone())
            .chain(parent.map(|p| p.join(&given)))
            .find(|p| p.is_file())
            .ok_or_else(|| {
                Error::input(
                    &summary,
                    format!(
                        "names the cube {}, which is not found from here nor next to the map directory: run `velmap fit CUBE --out DIR` on the cube",
                        given.display()
                    ),
                )
            })?;
        let anchors = v
            .get("anchors")
            .and_then(|a| a.as_array())
            .ok_or_else(|| bad("has no anchors list"))?
            .iter()
            .map(|a| {
                let name = a.get("name").and_then(|x| x.as_str());
                let x = a.get("x").and_then(|x| x.as_u64());
                let y = a.get("y").and_then(|x| x.as_u64());
                let r = a.get("radius").and_then(|x| x.as_f64());
                match (name, x, y, r) {
                    (Some(n), Some(x), Some(y), Some(r)) => {
                        Ok((n.to_string(), x as usize, y as usize, r))
                    }
                    _ => Err(bad("has an anchor without name, x, y and radius")),
                }
            })
            .collect::<Result<Vec<_>>>()?;
        if anchors.first().map(|a| a.0.as_str()) != Some("centre") {
            return Err(bad("has no centre anchor first in its anchors list"));
        }
        let redshift = v.get("redshift").and_then(|x| x.as_f64());
        let pairs = read_map_pairs(&pairs_csv, config.pair.bin_weights, split_obs_aa(redshift))?;
        Ok(MapDir {
            dir: dir.to_path_buf(),
            cube_path,
            config,
            nx,
            ny,
            n_selected,
            redshift,
            pa_deg: v.get("pa_deg").and_then(|x| x.as_f64()),
            anchors,
            pairs,
        })
    }
}

/// The rows of a map's `pairs.csv` that can be graph edges; bins bluer than `split_obs_aa`
/// (observed, Å) are the blue ones of the population correction, weighted as `how` (with
/// the file's `bin{j}_sd_kms`; a file without them, from a map made before bins were
/// weighted, gives equal weights, as its `dv_kms` had).
#[allow(clippy::type_complexity)]
fn read_map_pairs(
    path: &Path,
    how: BinWeights,
    split_obs_aa: f64,
) -> Result<Vec<((usize, usize), (usize, usize), PairKind, Known)>> {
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
    let c = [
        col("a_x")?,
        col("a_y")?,
        col("b_x")?,
        col("b_y")?,
        col("kind")?,
        col("dv_kms")?,
        col("sigma_kms")?,
        col("n_bins_pass")?,
        col("fit")?,
    ];
    // Each bin's lower limit, two estimates and pass flag (absent from files of old maps).
    let n_bins = (0..)
        .take_while(|j| header.contains(&format!("bin{j}_pass").as_str()))
        .count();
    let bin_cols = (0..n_bins)
        .map(|j| {
            Ok((
                [
                    col(&format!("bin{j}_lo_aa"))?,
                    col(&format!("bin{j}_dv_ab_kms"))?,
                    col(&format!("bin{j}_dv_ba_kms"))?,
                    col(&format!("bin{j}_pass"))?,
                ],
                col(&format!("bin{j}_sd_kms")).ok(),
            ))
        })
        .collect::<Result<Vec<_>>>()?;
    let kinds = [
        PairKind::RefSpaxel,
        PairKind::RefAnchor,
        PairKind::AnchorSpaxel,
        PairKind::AnchorCandidate,
        PairKind::AnchorAnchor,
    ];
    let mut out = Vec::new();
    for (ln, line) in lines.enumerate() {
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = |m: String| Error::input(path, format!("data row {}: {m}", ln + 1));
        if f.len() < header.len() {
            return Err(bad(format!(
                "expected {} columns, found {}",
                header.len(),
                f.len()
            )));
        }
        let int = |i: usize| {
            f[c[i]]
                .parse::<usize>()
                .map_err(|_| bad(format!("bad {} {:?}", header[c[i]], f[c[i]])))
        };
        let flt = |i: usize| -> Result<f64> {
            let t = f[c[i]];
            if t.is_empty() || t.eq_ignore_ascii_case("nan") {
                Ok(f64::NAN)
            } else {
                t.parse::<f64>()
                    .map_err(|_| bad(format!("bad {} {:?}", header[c[i]], t)))
            }
        };
        let kind = kinds
            .into_iter()
            .find(|k| k.name() == f[c[4]])
            .ok_or_else(|| bad(format!("unknown kind {:?}", f[c[4]])))?;
        if graph_kind(kind).is_none() {
            continue;
        }
        let value = |i: usize| -> Result<f64> {
            let t = f[i];
            if t.is_empty() {
                Ok(f64::NAN)
            } else {
                t.parse::<f64>()
                    .map_err(|_| bad(format!("bad {} {:?}", header[i], t)))
            }
        };
        let fit = int(8)? != 0;
        let mut passing = Vec::with_capacity(bin_cols.len());
        for (cols, sd) in bin_cols.iter().filter(|(c, _)| f[c[3]] == "1") {
            let (lo, ab, ba) = (value(cols[0])?, value(cols[1])?, value(cols[2])?);
            let sd = match sd {
                Some(i) => value(*i)?,
                None => f64::NAN,
            };
            if ab.is_finite() && ba.is_finite() {
                passing.push((lo, ab, ba, sd));
            }
        }
        let known = Known {
            dv_kms: flt(5)?,
            sigma_kms: flt(6)?,
            n_bins_pass: int(7)? as u32,
            fit,
            blue: if fit {
                excess_of_bins(passing, how, split_obs_aa)
            } else {
                None
            },
        };
        // The bounds of the edge readers ([`crate::global::graph`]): no spectrum pair has
        // |dv| beyond c/2 or an error outside [0.001 km/s, c/2].
        let half_c = 0.5 * crate::consts::C_KMS;
        if known.dv_kms.is_infinite() || known.dv_kms.abs() > half_c {
            return Err(bad(format!(
                "dv_kms {} is outside ±{half_c} km/s",
                known.dv_kms
            )));
        }
        if known.dv_kms.is_finite() && !(known.sigma_kms >= 0.001 && known.sigma_kms <= half_c) {
            return Err(bad(format!(
                "sigma_kms {} is outside [0.001, {half_c}] km/s",
                known.sigma_kms
            )));
        }
        out.push(((int(0)?, int(1)?), (int(2)?, int(3)?), kind, known));
    }
    Ok(out)
}

/// The graph of `velmap fit CUBE` rebuilt from a map directory `map` and its `cube`: the
/// map's selection and patches are recomputed from its settings (cheap), its pair
/// estimates are reused, and only the edges the map did not estimate are estimated.
/// Refuses, in one sentence, a cube that does not match the map.
pub fn build_graph_from_dir(
    cube: &Cube,
    map: &MapDir,
    sets: &EdgeSetConfig,
    progress: &dyn Progress,
) -> Result<Graph> {
    let mismatch = |what: String| {
        Error::input(
            &map.dir,
            format!(
                "(its summary.json and pairs.csv) does not match the cube {} ({what}): run `velmap map` again or `velmap fit CUBE --out DIR`",
                map.cube_path.display()
            ),
        )
    };
    if (cube.nx, cube.ny) != (map.nx, map.ny) {
        return Err(mismatch(format!(
            "grid {}x{} in the map, {}x{} in the cube",
            map.nx, map.ny, cube.nx, cube.ny
        )));
    }
    let selection = select(cube, &map.config.selection)?;
    if selection.spaxels.len() != map.n_selected {
        return Err(mismatch(format!(
            "{} selected spaxels in the map, {} from the cube",
            map.n_selected,
            selection.spaxels.len()
        )));
    }
    let positions: Vec<(usize, usize)> = selection.spaxels.iter().map(|s| (s.x, s.y)).collect();
    let node_at: HashMap<(usize, usize), usize> =
        positions.iter().enumerate().map(|(i, &p)| (p, i)).collect();
    let find = |xy: (usize, usize)| {
        node_at.get(&xy).copied().ok_or_else(|| {
            mismatch(format!(
                "spaxel {},{} is not selected in the cube",
                xy.0, xy.1
            ))
        })
    };
    let anchors: Vec<Anchor> = map
        .anchors
        .iter()
        .map(|(name, x, y, r)| {
            Ok(Anchor {
                name: name.clone(),
                node: find((*x, *y))?,
                x: *x,
                y: *y,
                radius: *r,
            })
        })
        .collect::<Result<_>>()?;
    let reference = anchors[0].node;
    let mut patch = assign_patches(&positions, &anchors, map.config.anchors.min_pair_distance);
    patch[reference] = 0;
    for (k, a) in anchors.iter().enumerate() {
        patch[a.node] = k;
    }
    let mut known = HashMap::new();
    for &(a, b, _, k) in &map.pairs {
        known.insert((find(a)?, find(b)?), k);
    }
    let mask = match (map.config.line_mask, map.redshift.or(map.config.redshift)) {
        (true, Some(z)) => LineMask::with_config(z, &map.config.mask),
        (true, None) => {
            return Err(mismatch(
                "the summary has no redshift for the line mask".to_string(),
            ))
        }
        _ => LineMask::none(),
    };
    let src = MapEdges {
        nodes: selection
            .spaxels
            .iter()
            .zip(&patch)
            .map(|(s, &p)| Node {
                x: s.x as f64,
                y: s.y as f64,
                snr: s.snr,
                patch: Some(p),
            })
            .collect(),
        index: selection.spaxels.iter().map(|s| s.index).collect(),
        anchors: anchors.iter().map(|a| a.node).collect(),
        reference,
        patch,
        known,
        smooth: &map.config.smooth,
        pair: &map.config.pair,
        mask: &mask,
        split_obs_aa: split_obs_aa(map.redshift),
    };
    estimate_edges(cube, &src, sets, progress)
}
