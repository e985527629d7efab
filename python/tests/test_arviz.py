"""ArviZ 1.x on velmap's fits: the DataTree, its diagnostics against velmap's own, and the
documented snippet (docs/data-model.md) run as written."""

import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO


def test_datatree_layout(fit_result):
    dt = fit_result.to_datatree()
    post = dt["posterior"]
    v = post["velocity"]
    assert v.dims == ("chain", "draw", "spaxel")
    assert v.shape == fit_result.draws.shape
    xy = fit_result.node_xy
    np.testing.assert_array_equal(post["x"].values, xy[:, 0])
    np.testing.assert_array_equal(post["y"].values, xy[:, 1])
    ss = dt["sample_stats"]
    for name in ("diverging", "energy", "tree_depth", "step_size", "n_steps", "lp"):
        assert ss[name].dims == ("chain", "draw"), name
    assert ss["diverging"].dtype == bool
    obs = dt["observed_data"]
    assert obs["dv_kms"].dims == ("edge",)
    assert len(obs["dv_kms"]) == len(fit_result.edges["dv_kms"])
    # Edge endpoints point at posterior spaxels: a spaxel-anchor edge joins two nodes.
    usable = obs["usable"].values
    assert np.all(obs["a"].values[usable] >= 0) and np.all(obs["b"].values[usable] >= 0)


def test_arviz_diagnostics_equal_velmaps(fit_result, az):
    """R-hat, bulk ESS and tail ESS (5% and 95% quantiles) from ArviZ equal velmap's
    RHAT, ESS_BULK and ESS_TAIL images to 1e-4."""
    dt = fit_result.to_datatree()
    rhat = az.rhat(dt, var_names=["velocity"])["velocity"].values
    ess_bulk = az.ess(dt, var_names=["velocity"], method="bulk")["velocity"].values
    ess_tail = az.ess(dt, var_names=["velocity"], method="tail", prob=(0.05, 0.95))["velocity"].values
    xy = fit_result.node_xy
    ours = {k: getattr(fit_result, k)[xy[:, 1], xy[:, 0]] for k in ("rhat", "ess_bulk", "ess_tail")}
    has = np.isfinite(ours["rhat"])  # the reference spaxel (v = 0 always) has none
    assert has.sum() == len(xy) - 1
    np.testing.assert_allclose(rhat[has], ours["rhat"][has], rtol=0, atol=1e-4)
    np.testing.assert_allclose(ess_bulk[has], ours["ess_bulk"][has], rtol=1e-4)
    np.testing.assert_allclose(ess_tail[has], ours["ess_tail"][has], rtol=1e-4)
    s = az.summary(dt, var_names=["velocity"])
    assert len(s) == len(xy)


def doc_snippet():
    """The ArviZ code block of docs/data-model.md (section 3.6)."""
    doc = (REPO / "docs" / "data-model.md").read_text()
    section = doc.split("### 3.6", 1)[1]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    return next(b for b in blocks if "arviz" in b)


def test_documented_snippet_runs(fit_result, tmp_path, az):
    if not hasattr(az, "__version__") or int(az.__version__.split(".")[0]) < 1:
        pytest.skip("the snippet is for the arviz 1.x package (Python >= 3.12)")
    fit_result.write(tmp_path / "fit")
    code = doc_snippet()
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert "ess_bulk" in out.stdout and "r_hat" in out.stdout


def test_example_script(small_mock, tmp_path):
    out = subprocess.run(
        [sys.executable, str(REPO / "examples" / "arviz_fit.py"), str(small_mock / "cube.fits"),
         "--out", str(tmp_path), "--draws", "200", "--tune", "200"],
        capture_output=True, text=True, timeout=600, env={"MPLBACKEND": "Agg", **__import__("os").environ},
    )
    assert out.returncode == 0, out.stderr
    assert "r_hat" in out.stdout
    for f in ("trace.png", "rank.png"):
        assert (tmp_path / f).stat().st_size > 10000, f
