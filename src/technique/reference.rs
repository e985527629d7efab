//! The reference spaxel: the zero point of every velocity in a map (DESIGN §3, §5).

use crate::error::{Error, Result};

/// Default radius, spaxels, around the footprint centre within which the reference is the
/// spaxel of highest S/N.
pub const DEFAULT_SEARCH_RADIUS: f64 = 5.0;

/// Choose the reference among nodes at `positions` with S/N `snr`.
///
/// - `given = Some((x, y))`: that spaxel, which must be among the nodes.
/// - otherwise: the highest-S/N node within `search_radius` spaxels of the footprint centre
///   (the mean position of all nodes); if none lies that close, the node nearest the centre.
pub fn choose_reference(
    positions: &[(usize, usize)],
    snr: &[f64],
    given: Option<(usize, usize)>,
    search_radius: f64,
) -> Result<usize> {
    if positions.is_empty() {
        return Err(Error::data(
            "no spaxel was selected, so there is no reference spaxel",
        ));
    }
    if let Some((gx, gy)) = given {
        return positions.iter().position(|&p| p == (gx, gy)).ok_or_else(|| {
            Error::config(format!(
                "--reference {gx},{gy} is not a selected spaxel (too few good pixels or outside the cube)"
            ))
        });
    }
    let n = positions.len() as f64;
    let cx = positions.iter().map(|p| p.0 as f64).sum::<f64>() / n;
    let cy = positions.iter().map(|p| p.1 as f64).sum::<f64>() / n;
    let dist = |i: usize| (positions[i].0 as f64 - cx).hypot(positions[i].1 as f64 - cy);
    let near: Vec<usize> = (0..positions.len())
        .filter(|&i| dist(i) <= search_radius)
        .collect();
    let best = if near.is_empty() {
        (0..positions.len()).min_by(|&a, &b| dist(a).total_cmp(&dist(b)))
    } else {
        near.into_iter().max_by(|&a, &b| {
            let (sa, sb) = (finite_or_min(snr[a]), finite_or_min(snr[b]));
            sa.total_cmp(&sb).then(dist(b).total_cmp(&dist(a)))
        })
    };
    Ok(best.expect("positions is not empty"))
}

fn finite_or_min(v: f64) -> f64 {
    if v.is_finite() {
        v
    } else {
        f64::MIN
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reference_is_highest_snr_near_the_centre_not_the_global_maximum() {
        let mut pos = Vec::new();
        let mut snr = Vec::new();
        for y in 0..21 {
            for x in 0..21 {
                pos.push((x, y));
                snr.push(if (x, y) == (0, 0) {
                    1000.0
                } else if (x, y) == (11, 9) {
                    50.0
                } else {
                    10.0
                });
            }
        }
        let r = choose_reference(&pos, &snr, None, 5.0).unwrap();
        assert_eq!(pos[r], (11, 9));
        let r = choose_reference(&pos, &snr, Some((3, 4)), 5.0).unwrap();
        assert_eq!(pos[r], (3, 4));
        assert!(choose_reference(&pos, &snr, Some((30, 4)), 5.0).is_err());
        assert!(choose_reference(&[], &[], None, 5.0).is_err());
    }
}
