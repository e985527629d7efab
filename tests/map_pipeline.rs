//! The local stage end to end on small mocks with known truth: centre and anchor
//! techniques, reference choice, anchor placement and patches, vector addition, outputs.

mod common;

use common::mocks::small_hexagon;
use velmap::progress::NoProgress;
use velmap::technique::{run_map, MapConfig, Technique};

/// Errors against the truth of the fit spaxels with S/N ≥ `snr_min`.
fn errors(map: &velmap::technique::LocalMap, truth: &[f64], snr_min: f64) -> Vec<f64> {
    map.spaxels
        .iter()
        .filter(|s| s.fit && s.snr >= snr_min)
        .map(|s| s.v_kms - truth[s.index])
        .collect()
}

fn median_abs(v: &[f64]) -> f64 {
    let mut a: Vec<f64> = v.iter().map(|x| x.abs()).collect();
    a.sort_by(f64::total_cmp);
    a[a.len() / 2]
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

#[test]
fn anchors_and_centre_maps_follow_the_truth() {
    let mock = small_hexagon(25.0, 3);
    let truth = &mock.truth.vel_kms;
    for technique in [Technique::Center, Technique::Anchors] {
        // The paper's anchor technique on this small (21 × 21), independent-noise footprint:
        // anchors from 2 spaxels out, nearest-anchor patches, direct reference → anchor links
        // (velmap's defaults keep anchors 5 spaxels out for MaNGA's correlated noise, which
        // leaves no room for them here).
        let cfg = MapConfig {
            technique,
            anchors: velmap::technique::AnchorConfig {
                min_radius: 2.0,
                min_pair_distance: 0.0,
                ..Default::default()
            },
            network: velmap::technique::network::NetworkConfig {
                enabled: false,
                ..Default::default()
            },
            ..MapConfig::default()
        };
        let map = run_map(&mock.cube, &cfg, &NoProgress).unwrap();
        let r = &map.spaxels[map.reference];
        assert_eq!((r.x, r.y), (10, 10), "the reference is the bright centre");
        assert_eq!(r.v_kms, 0.0);
        let n = map.spaxels.len();
        assert!(n > 180, "selected {n}");
        let nfit = map.n_fit();
        assert!(
            nfit as f64 > 0.9 * n as f64,
            "{technique}: {nfit} of {n} fit"
        );
        // The truth spans ±130 km/s here; at S/N ≥ 8 errors are a few km/s, at S/N 5-8 ~10.
        // Anchors add their own (lower-S/N) noise to every spaxel of their patch, so with a
        // single population they are a little noisier than the centre technique.
        let (limit, limit_mad) = if technique == Technique::Center {
            (10.0, 8.0)
        } else {
            (15.0, 12.0)
        };
        let rms8 = rms(&errors(&map, truth, 8.0));
        assert!(rms8 < limit, "{technique}: rms at S/N >= 8 {rms8:.1} km/s");
        let mad5 = median_abs(&errors(&map, truth, 5.0));
        assert!(
            mad5 < limit_mad,
            "{technique}: median |error| at S/N >= 5 {mad5:.1} km/s"
        );
        // The quoted sigmas are the right size: most errors within 3 of them.
        let within = map
            .spaxels
            .iter()
            .filter(|s| s.fit && s.index != map.spaxels[map.reference].index)
            .filter(|s| (s.v_kms - truth[s.index]).abs() < 3.0 * s.sigma_kms.max(2.0))
            .count();
        assert!(
            within as f64 > 0.7 * nfit as f64,
            "{technique}: {within} of {nfit} within 3 sigma"
        );
        // The map's redshift for the line mask came from the cube header.
        assert_eq!(map.redshift, Some(mock.config.redshift));
        match technique {
            Technique::Center => {
                assert_eq!(map.anchors.len(), 1);
                assert!(map.spaxels.iter().all(|s| s.patch == 0));
            }
            Technique::Anchors => {
                assert_eq!(map.anchors.len(), 9, "anchors: {:?}", map.anchors);
                // The PA measured from the white light is the disc's (60°), modulo 180°.
                let d = (map.pa_deg.unwrap() - 60.0).rem_euclid(180.0);
                assert!(d.min(180.0 - d) < 5.0, "PA {:?}", map.pa_deg);
                // Every spaxel is in the patch of its nearest anchor.
                for s in &map.spaxels {
                    let d = |k: usize| {
                        (s.x as f64 - map.anchors[k].x as f64)
                            .hypot(s.y as f64 - map.anchors[k].y as f64)
                    };
                    assert!((0..9).all(|k| d(s.patch) <= d(k) + 1e-9));
                }
                // An anchored spaxel's velocity is the vector sum of its two pairs.
                let s = map
                    .spaxels
                    .iter()
                    .find(|s| {
                        s.fit
                            && s.patch > 0
                            && map.anchors[s.patch].node
                                != map.spaxels.iter().position(|t| t == *s).unwrap()
                    })
                    .unwrap();
                let a = &map.anchors[s.patch];
                let node = map.spaxels.iter().position(|t| t.index == s.index).unwrap();
                let p_anchor = map
                    .pairs
                    .iter()
                    .find(|p| p.b == a.node && p.a == map.reference && p.estimate.fit)
                    .unwrap();
                let p_own = map
                    .pairs
                    .iter()
                    .find(|p| p.b == node && p.a == a.node)
                    .unwrap();
                assert!(
                    (s.v_kms - (p_anchor.estimate.dv_kms + p_own.estimate.dv_kms)).abs() < 1e-9
                );
                assert!(
                    (s.sigma_kms - p_anchor.estimate.sigma_kms.hypot(p_own.estimate.sigma_kms))
                        .abs()
                        < 1e-9
                );
            }
        }
    }
}

#[test]
fn given_reference_pa_and_radii_are_used() {
    let mock = small_hexagon(25.0, 5);
    let mut cfg = MapConfig::default();
    cfg.reference = Some((11, 10));
    cfg.anchors.pa_deg = Some(60.0);
    cfg.anchors.radii = Some([6.0, 3.0, 4.0, 4.0]);
    let map = run_map(&mock.cube, &cfg, &NoProgress).unwrap();
    let r = &map.spaxels[map.reference];
    assert_eq!((r.x, r.y), (11, 10));
    assert_eq!(map.pa_deg, Some(60.0));
    for a in &map.anchors[1..] {
        let want = match a.name.as_str() {
            n if n.starts_with("major") => 6.0,
            n if n.starts_with("minor") => 3.0,
            _ => 4.0,
        };
        assert!(
            (a.radius - want).abs() <= 0.75,
            "{} at radius {}",
            a.name,
            a.radius
        );
    }
    // A reference that is not a selected spaxel is a configuration error, not a panic.
    cfg.reference = Some((0, 0));
    let e = run_map(&mock.cube, &cfg, &NoProgress).unwrap_err();
    assert!(e.to_string().contains("not a selected spaxel"), "{e}");
}
