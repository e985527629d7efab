"""Publication figures of velmap's results with matplotlib and astropy's WCSAxes.

Used by :meth:`velmap.MapResult.plot_velocity` and friends. matplotlib is an optional
dependency (``pip install matplotlib`` or ``pip install 'velmap[plot]'``): it is imported
only when a figure is drawn.

Conventions, as in the CLI's figures: maps are drawn on the cube's pixel grid with the
sky coordinates of its WCS (WCSAxes: right ascension and declination; for MaNGA, north up
and east to the left), N and E arrows computed from the WCS, the reference spaxel marked
with a cross, and the PSF as a circle of diameter FWHM in the lower left (the header's
``RFWHM``/``GFWHM``..., else 2.5 arcsec for 0.5-arcsec spaxels, labelled "assumed").
Rotation curves are along the major axis through the reference spaxel, radius in arcsec;
with a redshift, a top axis gives kpc (flat LambdaCDM, H0 = 70 km/s/Mpc, Om = 0.3, the
CLI's ``velmap::output::sky::kpc_per_arcsec``).
"""

from typing import Any, Optional, Tuple

import numpy as np

#: PSF FWHM assumed for 0.5-arcsec spaxels when the header gives none, arcsec.
DEFAULT_PSF_FWHM_ARCSEC = 2.5
H0 = 70.0
OM0 = 0.3


def _pyplot():
    try:
        import matplotlib.pyplot as plt
    except ImportError as e:  # pragma: no cover - exercised without matplotlib
        raise ImportError(
            "velmap's plot_* methods need matplotlib, an optional dependency: "
            "pip install matplotlib (or pip install 'velmap[plot]')"
        ) from e
    return plt


def pixel_scale_arcsec(wcs) -> float:
    """Spaxel size in arcsec (square root of the pixel area), 0.5 without a WCS."""
    if wcs is None:
        return 0.5
    from astropy.wcs.utils import proj_plane_pixel_area

    return float(np.sqrt(proj_plane_pixel_area(wcs.celestial)) * 3600.0)


def north_east_pixels(wcs, at: Tuple[float, float]) -> Tuple[np.ndarray, np.ndarray]:
    """Unit vectors (pixel x, y) toward north and east at pixel ``at``, from the WCS
    (north +y and east -x without one)."""
    if wcs is None:
        return np.array([0.0, 1.0]), np.array([-1.0, 0.0])
    ra, dec = wcs.celestial.pixel_to_world_values(at[0], at[1])
    d = 1.0 / 3600.0
    p0 = np.array([at[0], at[1]], dtype=float)
    pn = np.array(wcs.celestial.world_to_pixel_values(ra, dec + d), dtype=float)
    pe = np.array(
        wcs.celestial.world_to_pixel_values(ra + d / np.cos(np.radians(dec)), dec), dtype=float
    )
    n, e = pn - p0, pe - p0
    return n / np.hypot(*n), e / np.hypot(*e)


def psf_fwhm(header, scale_arcsec: float) -> Tuple[Optional[float], str]:
    """``(FWHM arcsec, source)`` from a primary header, else the MaNGA default for 0.5-arcsec
    spaxels, else ``(None, "")``."""
    for k in ("RFWHM", "GFWHM", "IFWHM", "ZFWHM", "PSFFWHM", "FWHM", "SEEING"):
        v = header.get(k) if header is not None else None
        if isinstance(v, (int, float)) and 0 < v < 60:
            return float(v), k
    if abs(scale_arcsec - 0.5) < 0.01:
        return DEFAULT_PSF_FWHM_ARCSEC, "assumed"
    return None, ""


def kpc_per_arcsec(z: float) -> float:
    """Projected kpc per arcsec at redshift ``z`` (flat LambdaCDM, H0 = 70, Om = 0.3)."""
    from astropy.cosmology import FlatLambdaCDM

    return float(FlatLambdaCDM(H0=H0, Om0=OM0).kpc_proper_per_arcmin(z).value / 60.0)


def map_figure(
    image: np.ndarray,
    wcs,
    *,
    title: str,
    label: str,
    reference: Optional[Tuple[int, int]] = None,
    header=None,
    diverging: bool = True,
    vmin: Optional[float] = None,
    vmax: Optional[float] = None,
    cmap: Optional[str] = None,
    figsize: Tuple[float, float] = (6.4, 5.6),
) -> Any:
    """A map figure: ``image`` ([y, x]) on WCSAxes (plain pixel axes without a WCS), a
    colour bar labelled ``label``, compass, reference cross and PSF circle. Diverging maps
    (velocities) are symmetric about 0 (RdBu_r, ± the 98th percentile of |v| by default);
    others use viridis from 0."""
    plt = _pyplot()
    from matplotlib.patches import Circle

    img = np.asarray(image, dtype=float)
    finite = img[np.isfinite(img)]
    if diverging:
        lim = float(np.percentile(np.abs(finite), 98)) if finite.size else 1.0
        lim = lim if lim > 0 else 1.0
        vmin = -lim if vmin is None else vmin
        vmax = lim if vmax is None else vmax
        cmap = cmap or "RdBu_r"
    else:
        vmin = 0.0 if vmin is None else vmin
        hi = float(np.percentile(finite, 98)) if finite.size else 1.0
        vmax = (hi if hi > vmin else vmin + 1.0) if vmax is None else vmax
        cmap = cmap or "viridis"
    fig = plt.figure(figsize=figsize)
    if wcs is not None:
        ax = fig.add_subplot(projection=wcs.celestial)
        ra, dec = ax.coords[0], ax.coords[1]
        ra.set_axislabel("Right ascension (ICRS)")
        dec.set_axislabel("Declination (ICRS)")
        ra.set_major_formatter("hh:mm:ss.s")
        dec.set_major_formatter("dd:mm:ss")
    else:
        ax = fig.add_subplot()
        ax.set_xlabel("x (spaxel)")
        ax.set_ylabel("y (spaxel)")
    im = ax.imshow(img, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    fig.colorbar(im, ax=ax, label=label, fraction=0.046, pad=0.04)
    ax.set_title(title)
    ny, nx = img.shape
    if reference is not None:
        ax.plot(reference[0], reference[1], marker="+", color="k", ms=12, mew=2, ls="none",
                label="reference spaxel")
    # Compass in the upper right, from the WCS.
    at = (0.85 * (nx - 1), 0.85 * (ny - 1))
    north, east = north_east_pixels(wcs, at)
    arm = 0.1 * max(nx, ny)
    for vec, name in ((north, "N"), (east, "E")):
        tip = (at[0] + arm * vec[0], at[1] + arm * vec[1])
        ax.annotate("", xy=tip, xytext=at, arrowprops=dict(arrowstyle="->", color="k", lw=1.5))
        ax.text(at[0] + 1.35 * arm * vec[0], at[1] + 1.35 * arm * vec[1], name,
                ha="center", va="center", fontsize=11)
    scale = pixel_scale_arcsec(wcs)
    fwhm, source = psf_fwhm(header, scale)
    if fwhm is not None:
        r = 0.5 * fwhm / scale
        c = (r + 1.0, r + 1.0)
        ax.add_patch(Circle(c, r, facecolor="0.5", alpha=0.4, edgecolor="k"))
        ax.text(c[0] + r + 0.8, c[1], f"PSF {fwhm:.2g}″ ({source})", va="center", fontsize=8)
    ax.set_xlim(-0.5, nx - 0.5)
    ax.set_ylim(-0.5, ny - 0.5)
    return fig


def rotation_curve_figure(
    velocity: np.ndarray,
    wcs,
    reference: Tuple[int, int],
    pa_deg: float,
    *,
    title: str,
    error: Optional[np.ndarray] = None,
    band68: Optional[Tuple[np.ndarray, np.ndarray]] = None,
    band95: Optional[Tuple[np.ndarray, np.ndarray]] = None,
    redshift: Optional[float] = None,
    half_width: float = 0.75,
    label: str = "measured",
    figsize: Tuple[float, float] = (6.4, 4.4),
) -> Any:
    """Velocity along the major axis (PA ``pa_deg`` east of north, through ``reference``):
    spaxels within ``half_width`` spaxels of the axis, radius in arcsec (+ toward the PA),
    with 1-sigma error bars or 68%/95% bands; a kpc axis on top when ``redshift`` is given."""
    plt = _pyplot()
    v = np.asarray(velocity, dtype=float)
    ny, nx = v.shape
    north, east = north_east_pixels(wcs, reference)
    t = np.radians(pa_deg)
    u = np.cos(t) * north + np.sin(t) * east
    u = u / np.hypot(*u)
    yy, xx = np.mgrid[0:ny, 0:nx]
    dx, dy = xx - reference[0], yy - reference[1]
    along = dx * u[0] + dy * u[1]
    perp = np.abs(dx * u[1] - dy * u[0])
    sel = (perp <= half_width) & np.isfinite(v)
    order = np.argsort(along[sel])
    scale = pixel_scale_arcsec(wcs)
    r = along[sel][order] * scale
    vals = v[sel][order]
    fig = plt.figure(figsize=figsize)
    ax = fig.add_subplot()
    if band95 is not None:
        ax.fill_between(r, band95[0][sel][order], band95[1][sel][order], color="C0", alpha=0.15,
                        lw=0, label="95% credible")
    if band68 is not None:
        ax.fill_between(r, band68[0][sel][order], band68[1][sel][order], color="C0", alpha=0.3,
                        lw=0, label="68% credible")
    if error is not None:
        ax.errorbar(r, vals, yerr=np.asarray(error, dtype=float)[sel][order], fmt="o", ms=4,
                    color="C0", label=f"{label} (1σ)")
    else:
        ax.plot(r, vals, "o-", ms=4, color="C0", label=label)
    ax.axhline(0.0, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel(f"radius along the major axis (arcsec; PA {pa_deg:.0f}° E of N)")
    ax.set_ylabel("velocity relative to the reference (km/s)")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=9)
    if redshift is not None and redshift > 0:
        k = kpc_per_arcsec(redshift)
        top = ax.secondary_xaxis("top", functions=(lambda a: a * k, lambda b: b / k))
        top.set_xlabel(f"radius (kpc; z = {redshift:.4f}, flat ΛCDM H0 = 70, Ωm = 0.3)")
    fig.tight_layout()
    return fig
