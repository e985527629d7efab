"""The plot_* methods of MapResult and FitResult: matplotlib Figures on WCSAxes with the
expected labels, and the figure formats of write()."""

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from velmap import _plot  # noqa: E402


def _labels(fig):
    ax = fig.axes[0]
    return ax.coords[0].get_axislabel(), ax.coords[1].get_axislabel()


@pytest.mark.parametrize("which", ["local_map", "fit_result"])
def test_maps_are_on_the_sky(which, request):
    res = request.getfixturevalue(which)
    for method, unit in (("plot_velocity", "velocity relative to the reference (km/s)"),
                         ("plot_uncertainty", None)):
        fig = getattr(res, method)()
        assert isinstance(fig, Figure)
        ra, dec = _labels(fig)
        assert ra.startswith("Right ascension") and dec.startswith("Declination")
        # the WCSAxes projection: the axes carry the cube's WCS
        assert hasattr(fig.axes[0], "wcs")
        cbar = fig.axes[-1]
        assert "km/s" in cbar.get_ylabel()
        if unit:
            assert cbar.get_ylabel() == unit
        title = fig.axes[0].get_title()
        assert title.startswith("MOCK-") and ":" in title
        texts = [t.get_text() for t in fig.axes[0].texts]
        assert "N" in texts and "E" in texts
        assert any(t.startswith("PSF") for t in texts)
        plt.close(fig)


@pytest.mark.parametrize("which", ["local_map", "fit_result"])
def test_rotation_curve_in_arcsec_and_kpc(which, request):
    res = request.getfixturevalue(which)
    fig = res.plot_rotation_curve()
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("radius along the major axis (arcsec")
    assert ax.get_ylabel() == "velocity relative to the reference (km/s)"
    assert res.redshift == pytest.approx(0.0282, abs=0.002)
    # the kpc axis on top
    tops = [c for c in ax.child_axes if "kpc" in c.get_xlabel()]
    assert tops, "no kpc axis"
    line = ax.lines[0] if ax.lines else None
    assert line is not None or ax.collections
    fig2 = res.plot_rotation_curve(pa=90.0)
    assert "PA 90°" in fig2.axes[0].get_xlabel()
    plt.close("all")


def test_geometry_helpers():
    # MaNGA-like WCS, north up, east left, 0.5" spaxels
    from astropy.wcs import WCS

    w = WCS(naxis=2)
    w.wcs.ctype = ["RA---TAN", "DEC--TAN"]
    w.wcs.cdelt = [-0.5 / 3600, 0.5 / 3600]
    w.wcs.crval = [180.0, 30.0]
    w.wcs.crpix = [11, 11]
    assert _plot.pixel_scale_arcsec(w) == pytest.approx(0.5)
    n, e = _plot.north_east_pixels(w, (10, 10))
    np.testing.assert_allclose(n, [0, 1], atol=1e-4)
    np.testing.assert_allclose(e, [-1, 0], atol=1e-4)  # 1″ step: tangent-plane curvature
    # rotated by 30 degrees
    t = np.radians(30.0)
    w.wcs.pc = [[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]]
    n, e = _plot.north_east_pixels(w, (10, 10))
    np.testing.assert_allclose(n, [np.sin(t), np.cos(t)], atol=1e-5)
    assert _plot.psf_fwhm({"RFWHM": 2.6}, 0.5) == (2.6, "RFWHM")
    assert _plot.psf_fwhm({}, 0.5) == (2.5, "assumed")
    # same scale as the CLI (flat LambdaCDM H0 = 70, Om = 0.3)
    assert _plot.kpc_per_arcsec(0.1) == pytest.approx(1.8443, rel=1e-3)


@pytest.mark.parametrize("fmt,magic", [("png", b"\x89PNG"), ("svg", b"<svg"), ("pdf", b"%PDF-")])
def test_write_figure_formats(local_map, tmp_path, fmt, magic):
    paths = local_map.write(tmp_path / fmt, figure_format=fmt)
    figs = [p for p in paths if p.endswith("." + fmt)]
    assert any(p.endswith("velocity_map." + fmt) for p in figs)
    data = open([p for p in figs if p.endswith("velocity_map." + fmt)][0], "rb").read()
    assert magic in data[:400]
    if fmt == "pdf":
        assert data.rstrip().endswith(b"%%EOF")
    with pytest.raises(ValueError, match="figure format"):
        local_map.write(tmp_path / "bad", figure_format="jpg")
