"""velmap.compare: a map against a DAP-style MAPS file (here velmap's own maps.fits shifted by a
known frame), the same numbers as ``velmap compare``."""

import numpy as np
import pytest
from astropy.io import fits

C = 299792.458


def test_compare_recovers_a_frame_shift(local_map, tmp_path):
    import velmap

    mapdir = tmp_path / "map"
    local_map.write(mapdir)
    refcz = local_map.refcz
    # A DAP-like file: velmap's velocities in a frame 250 km/s below REFCZ (exactly), plus 5 km/s.
    cz_dap = refcz - 250.0
    with fits.open(mapdir / "maps.fits") as h:
        vel = np.asarray(h["STELLAR_VEL"].data, dtype=np.float64)
        u = (refcz - cz_dap) / (1 + cz_dap / C)
        h["STELLAR_VEL"].data = u + vel + u * vel / C + 5.0
        h[0].header["SCINPVEL"] = cz_dap
        h.writeto(tmp_path / "dap.fits")
    r = velmap.compare(mapdir, tmp_path / "dap.fits", out=tmp_path / "cmp")
    assert r.offset_robust_kms == pytest.approx(-5.0, abs=0.01)  # 5 km/s / (1 + V/c)
    assert r.stats["dap_cz_source"] == "SCINPVEL"
    assert r.all["rms_diff_kms"] < 0.01
    assert sum(b["n"] for b in r.snr_bins) + r.stats["n_below_snr2"] == r.all["n"]
    cols = r.spaxels
    assert len(cols["x"]) == len(cols["diff_kms"]) > 0
    assert (tmp_path / "cmp" / "compare.json").is_file()
    with pytest.raises(OSError, match="already exists"):
        velmap.compare(mapdir, tmp_path / "dap.fits", out=tmp_path / "cmp")  # exists, no force
