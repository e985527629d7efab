//! Everything `velmap map` writes for a local map: `maps.fits`, `pairs.csv`,
//! `summary.json` and the paper's figures.

use crate::consts::C_KMS;
use crate::cube::select::RejectReason;
use crate::cube::CubeMeta;
use crate::output::images::Card;
use crate::output::maps::{write_local_maps, LocalMapImages, DISCONNECTED, NEARBOUND, NOCOV, NOTFIT, NOTSELECTED};
use crate::output::summary::{map_summary, to_json};
use crate::output::OutputSet;
use crate::technique::LocalMap;
use crate::Result;

/// The files a local map run writes, relative to its output directory.
pub const LOCAL_OUTPUTS: &[&str] = &["maps.fits", "pairs.csv", "summary.json"];

/// The map images of `map` on its spatial grid.
pub fn map_images<'a>(map: &LocalMap, meta: &'a CubeMeta) -> Result<LocalMapImages<'a>> {
    let n = map.nx * map.ny;
    let mut vel = vec![f64::NAN; n];
    let mut ivar = vec![0.0; n];
    let mut mask = vec![NOCOV; n];
    let mut snr = vec![f64::NAN; n];
    let mut nbp = vec![-1; n];
    let mut cmin = vec![f64::NAN; n];
    let mut patch = vec![-1; n];
    for r in &map.selection.rejections {
        mask[r.index] = if r.reason == RejectReason::NoGoodPixels { NOCOV } else { NOTSELECTED };
        snr[r.index] = r.snr.unwrap_or(f64::NAN);
    }
    for s in &map.spaxels {
        let i = s.index;
        snr[i] = s.snr;
        nbp[i] = s.n_bins_pass as i32;
        cmin[i] = if s.c_min.is_finite() { s.c_min } else { f64::NAN };
        patch[i] = s.patch as i32;
        if s.fit {
            vel[i] = s.v_kms;
            ivar[i] = if s.sigma_kms > 0.0 { 1.0 / (s.sigma_kms * s.sigma_kms) } else { 0.0 };
            mask[i] = 0;
        } else {
            let mut m = NOTFIT;
            if s.at_edge {
                m |= NEARBOUND;
            }
            if s.anchor_failed {
                m = DISCONNECTED | (m & NEARBOUND);
            }
            mask[i] = m;
        }
    }
    let r = &map.spaxels[map.reference];
    let config_json = serde_json::to_string(&map.config)
        .map_err(|e| crate::Error::data(format!("cannot serialise the configuration: {e}")))?;
    Ok(LocalMapImages {
        meta,
        nx: map.nx,
        ny: map.ny,
        vel_kms: vel,
        vel_ivar: ivar,
        vel_mask: mask,
        snr,
        nbins_pass: nbp,
        cmin,
        patch,
        ref_xy: (r.x, r.y),
        ref_cz_kms: map.redshift.map(|z| z * C_KMS),
        config_json,
        extra_primary: vec![
            Card::str("TECHNIQ", map.config.technique.to_string(), "velmap technique"),
            Card::str("SMOOTH", map.config.smooth.kind.to_string(), "velmap smoother"),
            Card::float("CRITSCAL", map.config.pair.crit_scale, "criterion scale c"),
        ],
    })
}

/// Write `maps.fits`, `pairs.csv`, `summary.json` and the figures of `map` into `out`
/// (under temporary names until `out` is committed).
pub fn write_local_outputs(map: &LocalMap, meta: &CubeMeta, out: &mut OutputSet) -> Result<()> {
    let images = map_images(map, meta)?;
    write_local_maps(&out.reserve("maps.fits")?, &images)?;
    let p = out.reserve("pairs.csv")?;
    std::fs::write(&p, crate::output::pairs::pairs_csv(map)).map_err(|e| crate::Error::output(&p, e.to_string()))?;
    let p = out.reserve("summary.json")?;
    std::fs::write(&p, to_json(&map_summary(map, meta))?).map_err(|e| crate::Error::output(&p, e.to_string()))?;
    Ok(())
}
