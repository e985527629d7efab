"""Type stubs of the velmap package. Units: velocities km/s (line of sight, positive =
receding, relative to the reference spaxel), wavelengths vacuum Å, maps indexed [y, x].
The keyword options (``**opts``) are the CLI's: ``velmap.options(command)`` lists them with
their documentation and defaults."""

import os
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import numpy as np
import xarray

from . import _velmap

__version__: str

PathLike = Union[str, "os.PathLike[str]"]
# None; True (tqdm bar when installed, else printed lines); a tqdm class; or f(stage, done, total).
Progress = Union[None, bool, type, Callable[[str, int, int], Any]]

def options(command: str) -> Dict[str, Dict[str, Any]]:
    """``{name: {"help", "default", "flag"}}`` of ``map``, ``fit`` or ``pair``."""

class Cube:
    wave: np.ndarray  # (nwave,), Å vacuum
    flux: np.ndarray  # (ny, nx, nwave) float32, file unit
    ivar: np.ndarray  # (ny, nx, nwave) float32, (file unit)^-2
    good: np.ndarray  # (ny, nx, nwave) bool
    nx: int
    ny: int
    nwave: int
    object: Optional[str]
    redshift: Optional[float]
    bunit: Optional[str]
    path: str
    @property
    def wcs(self) -> Any: ...  # astropy.wcs.WCS (2 axes) or None
    def spectrum(self, x: int, y: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]: ...

def read_cube(path: PathLike) -> Cube: ...

class PairResult:
    dv_kms: np.ndarray  # (n,), v_B - v_A, km/s
    sigma_kms: np.ndarray  # (n,), km/s
    n_bins_pass: np.ndarray  # (n,) int
    fit: np.ndarray  # (n,) bool
    c_min: np.ndarray  # (n,)
    bin_lo_aa: np.ndarray  # (n, n_bins), Å
    bin_hi_aa: np.ndarray  # (n, n_bins), Å
    bin_dv_ab_kms: np.ndarray  # (n, n_bins), km/s, NaN = none
    bin_dv_ba_kms: np.ndarray  # (n, n_bins), km/s, NaN = none
    bin_at_edge_ab: np.ndarray  # (n, n_bins), 0/1
    bin_at_edge_ba: np.ndarray  # (n, n_bins), 0/1
    bin_pass: np.ndarray  # (n, n_bins), 0/1
    bin_c_min: np.ndarray  # (n, n_bins)
    line_mask_z: Optional[float]
    line_mask_source: Optional[str]
    def __len__(self) -> int: ...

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
    progress: Progress = None,
    **opts: Any,
) -> PairResult: ...

class MapResult:
    velocity: np.ndarray  # STELLAR_VEL, km/s, [y, x]
    ivar: np.ndarray  # (km/s)^-2
    mask: np.ndarray  # int32 bits, 0 = good
    snr: np.ndarray
    @property
    def mask_bits(self) -> Dict[str, int]: ...
    @property
    def wcs(self) -> Any: ...
    @property
    def reference(self) -> Tuple[int, int]: ...
    @property
    def refcz(self) -> Optional[float]: ...  # km/s
    @property
    def summary(self) -> Dict[str, Any]: ...
    @property
    def cube(self) -> Cube: ...
    def to_hdulist(self) -> Any: ...  # astropy.io.fits.HDUList of maps.fits
    def write(self, directory: PathLike, force: bool = False, figure_format: str = "png") -> List[str]: ...
    @property
    def pa(self) -> Optional[float]: ...  # degrees east of north
    @property
    def redshift(self) -> Optional[float]: ...
    # matplotlib Figures (matplotlib is optional: ImportError without it); WCSAxes in RA/Dec
    def plot_velocity(self, **kwargs: Any) -> Any: ...
    def plot_uncertainty(self, **kwargs: Any) -> Any: ...
    def plot_rotation_curve(self, pa: Optional[float] = None, **kwargs: Any) -> Any: ...

def map(cube: Union[Cube, PathLike], *, threads: Optional[int] = None, progress: Progress = None, **opts: Any) -> MapResult: ...

class FitResult:
    mean: np.ndarray  # STELLAR_VEL, km/s, [y, x]
    sd: np.ndarray
    q025: np.ndarray
    q160: np.ndarray
    q500: np.ndarray
    q840: np.ndarray
    q975: np.ndarray
    rhat: np.ndarray
    ess_bulk: np.ndarray
    ess_tail: np.ndarray
    mask: np.ndarray
    @property
    def mask_bits(self) -> Dict[str, int]: ...
    @property
    def wcs(self) -> Any: ...
    @property
    def draws(self) -> np.ndarray: ...  # (chain, draw, node), km/s
    @property
    def node_xy(self) -> np.ndarray: ...  # (node, 2): x, y
    @property
    def edges(self) -> Dict[str, Any]: ...
    @property
    def summary(self) -> Dict[str, Any]: ...
    def to_hdulist(self) -> Any: ...  # posterior.fits
    def draws_hdulist(self) -> Any: ...  # draws.fits
    def to_datatree(self) -> xarray.DataTree: ...
    def write(self, directory: PathLike, force: bool = False, figure_format: str = "png") -> List[str]: ...
    @property
    def pa(self) -> Optional[float]: ...  # degrees east of north
    @property
    def redshift(self) -> Optional[float]: ...
    @property
    def reference(self) -> Tuple[int, int]: ...
    # matplotlib Figures (matplotlib is optional: ImportError without it); WCSAxes in RA/Dec
    def plot_velocity(self, **kwargs: Any) -> Any: ...  # posterior mean
    def plot_uncertainty(self, **kwargs: Any) -> Any: ...  # posterior sd
    def plot_rotation_curve(self, pa: Optional[float] = None, **kwargs: Any) -> Any: ...  # 68%/95% bands

def fit(
    source: Union[MapResult, Cube, PathLike], *, threads: Optional[int] = None, progress: Progress = None, **opts: Any
) -> FitResult: ...
def read_draws(source: Any) -> xarray.DataTree: ...

class CompareResult:
    stats: Dict[str, Any]  # compare.json (docs/data-model.md §3.7)
    files: List[str]
    @property
    def offset_robust_kms(self) -> float: ...  # velmap - DAP, km/s
    @property
    def offset_at_reference_kms(self) -> Optional[float]: ...
    @property
    def snr_bins(self) -> List[Dict[str, Any]]: ...
    @property
    def all(self) -> Dict[str, Any]: ...
    @property
    def slope(self) -> Dict[str, Any]: ...
    @property
    def spaxels(self) -> Dict[str, np.ndarray]: ...  # compare.csv columns

def compare(
    map_dir: PathLike,
    dap_maps: PathLike,
    *,
    dap_cz: Optional[float] = None,
    snr: str = "dap",
    out: Optional[PathLike] = None,
    force: bool = False,
) -> CompareResult: ...
