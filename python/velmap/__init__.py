"""velmap from Python: template-free stellar velocity maps from IFU cubes.

A thin layer over the Rust library that the ``velmap`` command line uses:

- :func:`read_cube` reads a cube once into memory (numpy arrays, astropy WCS);
- :func:`pair` estimates v_B - v_A between spectra given as numpy arrays, one pair or
  thousands at once (in parallel, without the GIL);
- :func:`map` measures the local velocity map of a cube (the paper's method);
- :func:`fit` fits all spaxel velocities together (warm start, Laplace, NUTS);
- :func:`compare` sets a map beside a MaNGA DAP MAPS file's stellar velocities.

Options are those of the command line, with the same names (``search_kms`` for
``--search-kms``), defaults and documentation: :func:`options` lists them, and each
function's ``help()`` shows them. Velocities are in km/s, line of sight, positive =
receding; maps are relative to the reference spaxel. Spaxel ``(x, y)`` is ``data[y, x]``.

Long calls report progress to ``progress`` (a callable ``f(stage, done, total)``, ``True``
for a tqdm bar or printed lines, or None) and stop cleanly on Ctrl-C
(``KeyboardInterrupt``). ``threads`` sets the number of worker threads (default: one per
core); results do not depend on it.
"""

from __future__ import annotations

import io
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

import numpy as np

from . import _velmap

__all__ = [
    "CompareResult",
    "Cube",
    "FitResult",
    "MapResult",
    "PairResult",
    "compare",
    "fit",
    "map",
    "options",
    "pair",
    "read_cube",
    "read_draws",
]

__version__ = _velmap.version()

ProgressArg = Optional[Any]


# ------------------------------------------------------------------ options


def options(command: str) -> Dict[str, Dict[str, Any]]:
    """The options of ``command`` (``"map"``, ``"fit"`` or ``"pair"``), as the CLI has them.

    Returns ``{name: {"help": str, "default": str | None, "flag": bool}}`` with names in
    Python spelling (``search_kms``); ``default`` is the CLI's default as text, taken from
    the library's configuration defaults.
    """
    return {
        name: {"help": help_, "default": default, "flag": flag}
        for name, help_, default, flag in _velmap.options(command)
    }


def _word(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(value, (tuple, list, np.ndarray)):
        return ",".join(_word(v) for v in value)
    return str(value)


def _argv(command: str, opts: Dict[str, Any]) -> list:
    """Keyword options as the command line's words (``delta=2.0`` -> ``--delta 2.0``)."""
    known = options(command)
    words = []
    for name, value in opts.items():
        if name not in known:
            raise TypeError(
                f"velmap.{command}() got an unknown option '{name}'; "
                f"velmap.options('{command}') lists them"
            )
        if value is None:
            continue
        flag = "--" + name.replace("_", "-")
        if known[name]["flag"]:
            if not isinstance(value, (bool, np.bool_)):
                raise TypeError(f"velmap.{command}(): option '{name}' is True or False")
            if value:
                words.append(flag)
            continue
        # One word (`--crit-scale=-1.0`), so that a negative value is not taken for a flag.
        words.append(f"{flag}={_word(value)}")
    return words


def _options_doc(command: str) -> str:
    lines = []
    for name, o in options(command).items():
        default = "" if o["default"] is None else f" Default: {o['default']}."
        if o["flag"]:
            default = " Default: False."
        text = " ".join(o["help"].split())
        if text and not text.endswith("."):
            text += "."
        lines.append(f"    {name}: {text}{default}")
    return "\n".join(lines)


# ------------------------------------------------------------------ progress


class _Lines:
    """Progress as a printed line at most every ``every`` seconds."""

    def __init__(self, every: float = 10.0, stream=None):
        self.every, self.stream = every, stream or sys.stderr
        self.last, self.stage = 0.0, None

    def __call__(self, stage: str, done: int, total: int) -> None:
        now = time.monotonic()
        if stage != self.stage or done >= total or now - self.last >= self.every:
            self.stage, self.last = stage, now
            pct = f" ({100.0 * done / total:.1f}%)" if total else ""
            print(f"velmap: {stage} {done}/{total}{pct}", file=self.stream, flush=True)


class _Tqdm:
    """One tqdm bar per stage."""

    def __init__(self, tqdm_cls):
        self.cls, self.bar, self.stage = tqdm_cls, None, None

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage != self.stage:
            self.close()
            self.stage, self.bar = stage, self.cls(total=total, desc=stage, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _progress(progress: ProgressArg):
    """The callable behind ``progress=``: None, True (tqdm when installed, else lines), a
    tqdm class (``tqdm.auto.tqdm``), or a callable ``f(stage, done, total)``."""
    if progress is None or progress is False:
        return None
    if progress is True:
        try:
            from tqdm.auto import tqdm
        except ImportError:
            return _Lines()
        return _Tqdm(tqdm)
    if isinstance(progress, type):
        return _Tqdm(progress)
    if callable(progress):
        return progress
    raise TypeError("progress must be None, True, a tqdm class or a callable f(stage, done, total)")


def _call(fn, *args, progress: ProgressArg = None, threads: Optional[int] = None):
    cb = _progress(progress)
    try:
        return fn(*args, threads=threads, progress=cb)
    finally:
        if isinstance(cb, _Tqdm):
            cb.close()


# ------------------------------------------------------------------ FITS helpers


def _hdulist(write: Callable[[str], None], name: str):
    """The HDUList of a FITS file the library writes (read into memory, file removed)."""
    from astropy.io import fits

    with tempfile.TemporaryDirectory(prefix="velmap-") as d:
        path = os.path.join(d, name)
        write(path)
        with open(path, "rb") as f:
            data = f.read()
    return fits.HDUList([h.copy() for h in fits.open(io.BytesIO(data))])


def _wcs(header):
    from astropy.wcs import WCS

    return WCS(header, naxis=2) if "CTYPE1" in header else None


def _mask_bits(header) -> Dict[str, int]:
    """``{name: bit}`` from a mask HDU's ``BITn`` cards (the DAP's MASKNAME convention)."""
    bits = {}
    for key, value in header.items():
        if key.startswith("BIT") and key[3:].isdigit():
            bits[str(value)] = int(key[3:])
    return bits


# ------------------------------------------------------------------ cubes


class Cube:
    """A cube held in memory (from :func:`read_cube`).

    Attributes: ``wave`` (vacuum Å, ``(nwave,)``), ``flux`` and ``ivar`` (float32,
    ``(ny, nx, nwave)``: the spectrum of spaxel (x, y) is ``flux[y, x]``; ivar in (flux
    unit)^-2), ``good`` (bool, same shape), ``nx``, ``ny``, ``nwave``, ``wcs`` (the
    spatial astropy WCS, or None), ``object``, ``redshift`` (the file's z, or None),
    ``bunit``, ``path``.
    """

    def __init__(self, data: "_velmap.CubeData"):
        self._data = data
        self._cache: Dict[str, np.ndarray] = {}

    def _array(self, name: str) -> np.ndarray:
        if name not in self._cache:
            a = getattr(self._data, name)
            a.flags.writeable = False
            self._cache[name] = a
        return self._cache[name]

    wave = property(lambda self: self._array("wave"), doc="Vacuum wavelengths, Å, (nwave,).")
    flux = property(lambda self: self._array("flux"), doc="Flux, (ny, nx, nwave), float32.")
    ivar = property(
        lambda self: self._array("ivar"), doc="Inverse variance, (ny, nx, nwave), (flux unit)^-2."
    )
    good = property(lambda self: self._array("good"), doc="Good pixels, (ny, nx, nwave), bool.")
    nx = property(lambda self: self._data.nx, doc="Spaxels along NAXIS1.")
    ny = property(lambda self: self._data.ny, doc="Spaxels along NAXIS2.")
    nwave = property(lambda self: self._data.nwave, doc="Wavelength pixels.")
    object = property(lambda self: self._data.object, doc="OBJECT / PLATEIFU, or None.")
    redshift = property(lambda self: self._data.redshift, doc="The file's redshift z, or None.")
    bunit = property(lambda self: self._data.bunit, doc="Flux unit, or None.")
    path = property(lambda self: self._data.path, doc="The file read.")

    @property
    def wcs(self):
        """The spatial WCS (astropy ``WCS`` with two axes), or None when the file has none."""
        from astropy.io import fits

        cards = self._data.wcs_cards
        if "CTYPE1" not in cards:
            return None
        hdr = fits.Header()
        for k, v in cards.items():
            hdr[k] = v
        return _wcs(hdr)

    def spectrum(self, x: int, y: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(flux, ivar, good)`` of spaxel (x, y) (zero-based), float64/float64/bool."""
        if not (0 <= x < self.nx and 0 <= y < self.ny):
            raise IndexError(f"spaxel ({x}, {y}) is outside the {self.nx} x {self.ny} grid")
        return (
            self.flux[y, x].astype(np.float64),
            self.ivar[y, x].astype(np.float64),
            self.good[y, x].copy(),
        )

    def __repr__(self) -> str:
        return f"<velmap.Cube {self.path!r}: {self.nx} x {self.ny} spaxels, {self.nwave} pixels>"


def read_cube(path: "os.PathLike[str] | str") -> Cube:
    """Read a cube or spectra file: a MaNGA LOGCUBE (.fits/.fits.gz), a MUSE-style cube, the
    DAP test-spectra layout, or a text spectrum -- anything ``velmap info`` reads.

    Raises OSError naming the file when it cannot be read.
    """
    return Cube(_velmap.read_cube(os.fspath(path)))


# ------------------------------------------------------------------ pairs


@dataclass(frozen=True)
class PairResult:
    """Pairwise estimates v_B - v_A, one entry per pair (arrays of shape ``(n,)``; per-bin
    arrays ``(n, n_bins)``).

    Attributes:
        dv_kms: v_B - v_A, km/s (NaN when the pair did not fit).
        sigma_kms: its uncertainty, km/s (spread of the passing bins).
        n_bins_pass: bins passing the symmetry criterion.
        fit: whether the pair fits (at least the required bins passed).
        c_min: smallest criterion scale c at which enough bins pass.
        bin_lo_aa, bin_hi_aa: bin edges, Å (observed frame of B).
        bin_dv_ab_kms, bin_dv_ba_kms: the two directions' estimates per bin, km/s (NaN = none).
        bin_at_edge_ab, bin_at_edge_ba: the peak was at the edge of the search range (bool).
        bin_pass: the bin passed (bool). bin_c_min: the bin's c_min.
        line_mask_z: redshift of the emission-line mask (None when off).
        line_mask_source: where it came from (``z``, the file, or measured on A).
    """

    dv_kms: np.ndarray
    sigma_kms: np.ndarray
    n_bins_pass: np.ndarray
    fit: np.ndarray
    c_min: np.ndarray
    bin_lo_aa: np.ndarray
    bin_hi_aa: np.ndarray
    bin_dv_ab_kms: np.ndarray
    bin_dv_ba_kms: np.ndarray
    bin_at_edge_ab: np.ndarray
    bin_at_edge_ba: np.ndarray
    bin_pass: np.ndarray
    bin_c_min: np.ndarray
    line_mask_z: Optional[float]
    line_mask_source: Optional[str]

    def __len__(self) -> int:
        return len(self.dv_kms)


def _rows(a, name: str, nwave: int, dtype) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 1:
        a = a[None, :]
    elif a.ndim != 2:
        a = a.reshape(-1, a.shape[-1])
    if a.shape[-1] != nwave:
        raise ValueError(f"{name} has {a.shape[-1]} wavelength pixels, wave has {nwave}")
    return np.ascontiguousarray(a, dtype=dtype)


def pair(
    wave: np.ndarray,
    flux_a: np.ndarray,
    ivar_a: np.ndarray,
    flux_b: np.ndarray,
    ivar_b: np.ndarray,
    *,
    good_a: Optional[np.ndarray] = None,
    good_b: Optional[np.ndarray] = None,
    z: Optional[float] = None,
    threads: Optional[int] = None,
    progress: ProgressArg = None,
    **opts: Any,
) -> PairResult:
    """The paper's pairwise estimate v_B - v_A between spectra A and B (km/s, positive = B
    more redshifted): A smoothed and shifted against raw B in wavelength bins, both ways
    round, with the symmetry criterion.

    ``wave`` is the common vacuum wavelength grid (Å, log-uniform as MaNGA's); ``flux_*``
    and ``ivar_*`` are one spectrum ``(nwave,)`` or many ``(n, nwave)`` (any shape with the
    wavelength axis last); one A against many B (or the reverse) broadcasts. ``good_*``
    (bool, default ``ivar > 0``) mark usable pixels. Each spectrum is smoothed once and the
    pairs run in parallel without the GIL, so all spaxels of a cube against one reference is
    one call::

        cube = velmap.read_cube("cube.fits")
        ref = cube.spectrum(17, 17)
        r = velmap.pair(cube.wave, ref[0], ref[1], cube.flux, cube.ivar,
                        good_a=ref[2], good_b=cube.good, z=0.0282)
        dv = r.dv_kms.reshape(cube.ny, cube.nx)

    ``z`` is the redshift of the emission-line mask; default: measured on the first A
    spectrum against the bundled MaStar template (as ``velmap pair``); pass
    ``no_line_mask=True`` to mask nothing.

    Options (as ``velmap pair``):
    """
    wave = np.ascontiguousarray(wave, dtype=np.float64).ravel()
    n = wave.size
    fa, ia = _rows(flux_a, "flux_a", n, np.float64), _rows(ivar_a, "ivar_a", n, np.float64)
    fb, ib = _rows(flux_b, "flux_b", n, np.float64), _rows(ivar_b, "ivar_b", n, np.float64)
    ga = _rows(good_a, "good_a", n, bool) if good_a is not None else (ia > 0) & np.isfinite(fa)
    gb = _rows(good_b, "good_b", n, bool) if good_b is not None else (ib > 0) & np.isfinite(fb)
    if z is not None:
        opts = dict(opts, z=z)
    out = _call(
        _velmap.pair, wave, fa, ia, ga, fb, ib, gb, _argv("pair", opts),
        progress=progress, threads=threads,
    )
    return PairResult(**out)


# ------------------------------------------------------------------ maps


class _VelocityFile:
    """What :class:`MapResult` and :class:`FitResult` share: images of one FITS file in the
    DAP's layout (``STELLAR_VEL`` and its mask), its header's reference spaxel and object
    name, and the run's summary JSON. A subclass gives ``to_hdulist()`` and ``_data``."""

    def _img(self, name: str) -> np.ndarray:
        return self.to_hdulist()[name].data

    mask = property(lambda self: self._img("STELLAR_VEL_MASK"), doc="Mask bits, 0 = good.")

    @property
    def mask_bits(self) -> Dict[str, int]:
        """``{name: bit}`` of :attr:`mask`, from the file's ``BITn`` cards."""
        return _mask_bits(self.to_hdulist()["STELLAR_VEL_MASK"].header)

    @property
    def wcs(self):
        """The spatial astropy WCS of the maps, or None."""
        return _wcs(self.to_hdulist()["STELLAR_VEL"].header)

    @property
    def reference(self) -> Tuple[int, int]:
        """The reference spaxel (x, y), zero-based."""
        h = self.to_hdulist()[0].header
        return int(h["REFX"]), int(h["REFY"])

    @property
    def summary(self) -> dict:
        return json.loads(self._data.summary_json())

    @property
    def pa(self) -> Optional[float]:
        """Major-axis position angle of the rotation curves, degrees east of north, or None."""
        return self._data.pa_deg

    def _title(self, what: str) -> str:
        name = self.to_hdulist()[0].header.get("OBJECT")
        return f"{name}: {what}" if name else what


class MapResult(_VelocityFile):
    """A local velocity map (from :func:`map`).

    The arrays are those of ``maps.fits`` (``[y, x]`` on the cube's grid): ``velocity``
    (``STELLAR_VEL``, km/s relative to the reference spaxel, NaN without a value),
    ``ivar`` ((km/s)^-2), ``mask`` (bits: :attr:`mask_bits`), ``snr``; ``wcs`` is the
    spatial WCS, ``reference`` the reference spaxel (x, y), ``refcz`` its c z (km/s) and
    ``summary`` the run's ``summary.json`` as a dict.
    """

    def __init__(self, data: "_velmap.MapData"):
        self._data = data
        self._hdul = None

    def to_hdulist(self):
        """``maps.fits`` as an astropy ``HDUList`` (in memory)."""
        if self._hdul is None:
            self._hdul = _hdulist(self._data.write_maps_fits, "maps.fits")
        return self._hdul

    def write(
        self, directory: "os.PathLike[str] | str", force: bool = False, figure_format: str = "png"
    ) -> list:
        """Write what ``velmap map`` writes (maps.fits, pairs.csv, summary.json, figures as
        ``figure_format``: ``"png"``, ``"svg"`` or ``"pdf"``) into ``directory``; returns the
        paths. Existing files need ``force=True``."""
        return [str(p) for p in self._data.write(os.fspath(directory), force, figure_format)]

    velocity = property(lambda self: self._img("STELLAR_VEL"), doc="km/s rel. to the reference, [y, x].")
    ivar = property(lambda self: self._img("STELLAR_VEL_IVAR"), doc="Inverse variance, (km/s)^-2.")
    snr = property(lambda self: self._img("SPX_SNR"), doc="DER_SNR per pixel.")

    @property
    def refcz(self) -> Optional[float]:
        """c z of the reference spaxel, km/s (None when unknown)."""
        return self.to_hdulist()[0].header.get("REFCZ")

    @property
    def cube(self) -> Cube:
        return Cube(self._data.cube)

    @property
    def redshift(self) -> Optional[float]:
        """The redshift the map used, or None."""
        return self._data.redshift

    def plot_velocity(self, **kwargs: Any):
        """The velocity map on the sky (matplotlib ``Figure``, WCSAxes in RA/Dec, colour bar
        in km/s, N/E compass, reference cross, PSF circle). ``kwargs`` go to the map
        drawing (``vmin``, ``vmax``, ``cmap``, ``figsize``). Needs matplotlib."""
        from . import _plot

        return _plot.map_figure(
            self.velocity, self.wcs, title=self._title("stellar velocity"),
            label="velocity relative to the reference (km/s)", reference=self.reference,
            header=self.to_hdulist()[0].header, diverging=True, **kwargs,
        )

    def plot_uncertainty(self, **kwargs: Any):
        """The 1-sigma velocity uncertainty map (``1/sqrt(ivar)``, km/s) on the sky, as
        :meth:`plot_velocity`. Needs matplotlib."""
        from . import _plot

        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.where(self.ivar > 0, 1.0 / np.sqrt(self.ivar), np.nan)
        return _plot.map_figure(
            err, self.wcs, title=self._title("velocity uncertainty (1σ)"),
            label="1σ uncertainty (km/s)", reference=self.reference,
            header=self.to_hdulist()[0].header, diverging=False, **kwargs,
        )

    def plot_rotation_curve(self, pa: Optional[float] = None, **kwargs: Any):
        """The velocity along the major axis through the reference spaxel (PA ``pa``, degrees
        east of north; default :attr:`pa`), radius in arcsec, 1-sigma error bars, a kpc axis
        on top when the redshift is known. Needs matplotlib."""
        from . import _plot

        pa = self.pa if pa is None else pa
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.where(self.ivar > 0, 1.0 / np.sqrt(self.ivar), np.nan)
        return _plot.rotation_curve_figure(
            self.velocity, self.wcs, self.reference, 0.0 if pa is None else pa,
            title=self._title("rotation curve"), error=err, redshift=self.redshift,
            label="local map", **kwargs,
        )

    def __repr__(self) -> str:
        s = self.summary
        return f"<velmap.MapResult {s.get('nx')} x {s.get('ny')}, reference {self.reference}>"


def map(
    cube: "Cube | os.PathLike[str] | str",
    *,
    threads: Optional[int] = None,
    progress: ProgressArg = None,
    **opts: Any,
) -> MapResult:
    """The local velocity map of ``cube`` (a :class:`Cube` or a path), as ``velmap map``:
    every selected spaxel against the reference (``technique="center"``) or through nine
    anchors (``"anchors"``, the default).

    Options (as ``velmap map``):
    """
    if not isinstance(cube, Cube):
        cube = read_cube(cube)
    data = _call(_velmap.map, cube._data, _argv("map", opts), progress=progress, threads=threads)
    return MapResult(data)


# ------------------------------------------------------------------ fits


def read_draws(source) -> Any:
    """The posterior draws of a ``draws.fits`` (a path or an astropy ``HDUList``) as an
    ArviZ-1.x ``xarray.DataTree``: group ``posterior`` with ``velocity`` (dims ``chain``,
    ``draw``, ``spaxel``; coords ``x``, ``y`` of each spaxel, km/s relative to the
    reference) and one variable per hyperparameter (``chain``, ``draw``), and group
    ``sample_stats`` (``diverging``, ``energy``, ``tree_depth``, ``step_size``, ``n_steps``,
    ``lp``) when the file has the ``SAMPLE_STATS`` table (NUTS fits)."""
    import xarray as xr
    from astropy.io import fits

    hdul = source if isinstance(source, fits.HDUList) else fits.open(source)
    draws = np.asarray(hdul["DRAWS"].data, dtype=np.float64)
    nc, nd, nn = draws.shape
    nodes = hdul["NODES"].data
    coords = {
        "chain": np.arange(nc),
        "draw": np.arange(nd),
        "spaxel": np.arange(nn),
        "x": ("spaxel", np.asarray(nodes["X"], dtype=np.int64)),
        "y": ("spaxel", np.asarray(nodes["Y"], dtype=np.int64)),
    }
    post = {"velocity": (("chain", "draw", "spaxel"), draws, {"units": "km/s"})}
    names = [h.name for h in hdul]
    if "HYPER_DRAWS" in names:
        hyp = np.asarray(hdul["HYPER_DRAWS"].data, dtype=np.float64)
        table = hdul["HYPER_NAMES"].data
        for k, (name, unit) in enumerate(zip(table["NAME"], table["UNIT"])):
            post[str(name).strip()] = (("chain", "draw"), hyp[:, :, k], {"units": str(unit).strip()})
    groups = {"posterior": xr.Dataset(post, coords=coords)}
    if "SAMPLE_STATS" in names:
        t = hdul["SAMPLE_STATS"].data
        kinds = {"diverging": bool, "tree_depth": np.int64, "n_steps": np.int64}
        stats = {}
        for col in t.columns.names:
            if col in ("CHAIN", "DRAW"):
                continue
            v = np.asarray(t[col], dtype=np.float64).reshape(nc, nd)
            stats[col.lower()] = (("chain", "draw"), v.astype(kinds.get(col.lower(), np.float64)))
        groups["sample_stats"] = xr.Dataset(
            stats, coords={"chain": np.arange(nc), "draw": np.arange(nd)}
        )
    return xr.DataTree.from_dict(groups)


class FitResult(_VelocityFile):
    """A global fit (from :func:`fit`).

    Posterior summary images (``[y, x]``, from ``posterior.fits``): ``mean``, ``sd``,
    ``q025``, ``q160``, ``q500``, ``q840``, ``q975`` (km/s relative to the reference),
    ``rhat``, ``ess_bulk``, ``ess_tail``, ``mask`` (bits: :attr:`mask_bits`); ``wcs``.
    Draws (from ``draws.fits``): ``draws`` (km/s, ``(chain, draw, node)``), ``node_xy``
    (``(node, 2)`` spaxel x, y). ``edges``: the observed data (dict of arrays: node indices
    ``a``, ``b``, local ``dv_kms`` and ``sigma_kms``, ``kind``, ``usable``). ``summary``:
    ``fit_summary.json`` as a dict. :meth:`to_datatree` gives ArviZ's view.
    """

    def __init__(self, data: "_velmap.FitData"):
        self._data = data
        self._post = None
        self._draws = None

    def to_hdulist(self):
        """``posterior.fits`` as an astropy ``HDUList`` (in memory)."""
        if self._post is None:
            self._post = _hdulist(self._data.write_posterior_fits, "posterior.fits")
        return self._post

    def draws_hdulist(self):
        """``draws.fits`` as an astropy ``HDUList`` (in memory)."""
        if self._draws is None:
            self._draws = _hdulist(self._data.write_draws_fits, "draws.fits")
        return self._draws

    def write(
        self, directory: "os.PathLike[str] | str", force: bool = False, figure_format: str = "png"
    ) -> list:
        """Write what ``velmap fit`` writes (posterior.fits, draws.fits, edges.csv,
        fit_summary.json, figures as ``figure_format``: ``"png"``, ``"svg"`` or ``"pdf"``)
        into ``directory``; returns the paths."""
        return [str(p) for p in self._data.write(os.fspath(directory), force, figure_format)]

    mean = property(lambda self: self._img("STELLAR_VEL"), doc="Posterior mean, km/s, [y, x].")
    sd = property(lambda self: self._img("STELLAR_VEL_SD"), doc="Posterior sd, km/s.")
    q025 = property(lambda self: self._img("STELLAR_VEL_Q025"), doc="2.5% quantile, km/s.")
    q160 = property(lambda self: self._img("STELLAR_VEL_Q160"), doc="16% quantile, km/s.")
    q500 = property(lambda self: self._img("STELLAR_VEL_Q500"), doc="Median, km/s.")
    q840 = property(lambda self: self._img("STELLAR_VEL_Q840"), doc="84% quantile, km/s.")
    q975 = property(lambda self: self._img("STELLAR_VEL_Q975"), doc="97.5% quantile, km/s.")
    rhat = property(lambda self: self._img("RHAT"), doc="Rank-normalised split R-hat.")
    ess_bulk = property(lambda self: self._img("ESS_BULK"), doc="Bulk ESS.")
    ess_tail = property(lambda self: self._img("ESS_TAIL"), doc="Tail ESS (5% and 95% quantiles).")

    @property
    def draws(self) -> np.ndarray:
        return np.asarray(self.draws_hdulist()["DRAWS"].data)

    @property
    def node_xy(self) -> np.ndarray:
        t = self.draws_hdulist()["NODES"].data
        return np.stack([np.asarray(t["X"]), np.asarray(t["Y"])], axis=1)

    @property
    def edges(self) -> Dict[str, Any]:
        return self._data.edges()

    @property
    def redshift(self) -> Optional[float]:
        """The reference spaxel's redshift (REFCZ / c), or None."""
        return self._data.redshift

    def plot_velocity(self, **kwargs: Any):
        """The posterior mean velocity map on the sky (matplotlib ``Figure``; as
        :meth:`MapResult.plot_velocity`). Needs matplotlib."""
        from . import _plot

        return _plot.map_figure(
            self.mean, self.wcs, title=self._title("posterior mean velocity"),
            label="velocity relative to the reference (km/s)", reference=self.reference,
            header=self.to_hdulist()[0].header, diverging=True, **kwargs,
        )

    def plot_uncertainty(self, **kwargs: Any):
        """The posterior sd map (km/s) on the sky. Needs matplotlib."""
        from . import _plot

        return _plot.map_figure(
            self.sd, self.wcs, title=self._title("posterior sd of the velocity"),
            label="posterior sd (km/s)", reference=self.reference,
            header=self.to_hdulist()[0].header, diverging=False, **kwargs,
        )

    def plot_rotation_curve(self, pa: Optional[float] = None, **kwargs: Any):
        """The posterior mean along the major axis through the reference spaxel (PA ``pa``,
        default :attr:`pa`) with 68% and 95% credible bands, radius in arcsec, kpc on top
        when the redshift is known. Needs matplotlib."""
        from . import _plot

        pa = self.pa if pa is None else pa
        return _plot.rotation_curve_figure(
            self.mean, self.wcs, self.reference, 0.0 if pa is None else pa,
            title=self._title("rotation curve (posterior)"), band68=(self.q160, self.q840),
            band95=(self.q025, self.q975), redshift=self.redshift, label="posterior mean",
            **kwargs,
        )

    def to_datatree(self):
        """The fit as an ArviZ-1.x ``xarray.DataTree``: ``posterior`` (``velocity`` with dims
        chain, draw, spaxel and coords x, y; the hyperparameters), ``sample_stats``
        (diverging, energy, tree_depth, step_size, n_steps, lp; NUTS only) and
        ``observed_data`` (the edges' local estimates ``dv_kms`` with dim ``edge`` and
        coords ``a``, ``b`` (spaxel indices), ``sigma_kms``, ``kind``). ``az.summary``,
        ``az.plot_trace`` and ``az.plot_rank`` take it as it is."""
        import xarray as xr

        dt = read_draws(self.draws_hdulist())
        e = self.edges
        xy = self.node_xy
        spaxel_of = {(int(x), int(y)): k for k, (x, y) in enumerate(xy)}
        a = np.array([spaxel_of.get((int(x), int(y)), -1) for x, y in zip(e["ax"], e["ay"])])
        b = np.array([spaxel_of.get((int(x), int(y)), -1) for x, y in zip(e["bx"], e["by"])])
        obs = xr.Dataset(
            {"dv_kms": (("edge",), np.asarray(e["dv_kms"]), {"units": "km/s"})},
            coords={
                "edge": np.arange(len(a)),
                "a": ("edge", a),
                "b": ("edge", b),
                "sigma_kms": ("edge", np.asarray(e["sigma_kms"])),
                "kind": ("edge", np.asarray(e["kind"], dtype=str)),
                "usable": ("edge", np.asarray(e["usable"])),
            },
        )
        dt["observed_data"] = xr.DataTree(obs)
        return dt

    def __repr__(self) -> str:
        s = self.summary
        return f"<velmap.FitResult model {s['model']['name']}, {s['n_fitted']} spaxels>"


def fit(
    source: "MapResult | Cube | os.PathLike[str] | str",
    *,
    threads: Optional[int] = None,
    progress: ProgressArg = None,
    **opts: Any,
) -> FitResult:
    """The global probabilistic fit of all spaxel velocities, as ``velmap fit``: from a
    :class:`MapResult` (its pairs are reused and the graph's further edges estimated on its
    cube) or a cube (:class:`Cube` or path; the anchors map runs first).

    Options (as ``velmap fit``):
    """
    if isinstance(source, MapResult):
        src = source._data
    elif isinstance(source, Cube):
        src = source._data
    else:
        src = read_cube(source)._data
    data = _call(_velmap.fit, src, _argv("fit", opts), progress=progress, threads=threads)
    return FitResult(data)


pair.__doc__ += "\n" + _options_doc("pair")
map.__doc__ += "\n" + _options_doc("map")
fit.__doc__ += "\n" + _options_doc("fit")


# ------------------------------------------------------------------ compare


class CompareResult:
    """What :func:`compare` found: ``stats`` is compare.json as a dict (docs/data-model.md
    §3.7), ``spaxels`` compare.csv as numpy columns; velocities km/s, velmap - DAP."""

    def __init__(self, stats: Dict[str, Any], csv_text: str, files: Sequence[str]):
        self.stats = stats
        self.files = [str(f) for f in files]
        self._csv = csv_text

    @property
    def offset_robust_kms(self) -> float:
        return self.stats["offset_robust_kms"]

    @property
    def offset_at_reference_kms(self) -> Optional[float]:
        return self.stats["offset_at_reference_kms"]

    @property
    def snr_bins(self) -> list:
        return self.stats["snr_bins"]

    @property
    def all(self) -> Dict[str, Any]:
        return self.stats["all"]

    @property
    def slope(self) -> Dict[str, Any]:
        return self.stats["slope"]

    @property
    def spaxels(self) -> Dict[str, np.ndarray]:
        lines = self._csv.splitlines()
        names = lines[0].split(",")
        rows = [line.split(",") for line in lines[1:]]
        cols: Dict[str, np.ndarray] = {}
        for k, name in enumerate(names):
            vals = [r[k] for r in rows]
            if name.endswith(("_kms", "_snr")) or name == "chi":
                cols[name] = np.array([float(v) if v else math.nan for v in vals])
            else:
                cols[name] = np.array([int(v) for v in vals], dtype=np.int64)
        return cols

    def __repr__(self) -> str:
        return (
            f"CompareResult({self.stats['n_units']} units, offset {self.offset_robust_kms:+.1f} km/s, "
            f"rms {self.all['rms_diff_kms']:.1f} km/s)"
        )


def compare(
    map_dir,
    dap_maps,
    *,
    dap_cz: Optional[float] = None,
    snr: str = "dap",
    out=None,
    force: bool = False,
) -> CompareResult:
    """Compare velmap's map (``map_dir``, a ``velmap map`` directory, or its maps.fits) with a
    MaNGA DAP MAPS file of the same cube, as ``velmap compare`` does (docs/compare.md): both
    in the DAP's frame exactly, the robust offset removed, statistics per S/N bin. ``dap_cz``
    (km/s) replaces the file's SCINPVEL; ``snr`` is ``"dap"`` or ``"velmap"``; with ``out``
    the outputs (compare.json, compare.csv, figures) are written there as the CLI writes them.
    """
    text, csv_text, files = _velmap.compare(
        os.fspath(map_dir),
        os.fspath(dap_maps),
        dap_cz,
        snr,
        None if out is None else os.fspath(out),
        force,
    )
    return CompareResult(json.loads(text), csv_text, files)

