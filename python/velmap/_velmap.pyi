"""The native module (python/src/lib.rs). Use the wrappers of ``velmap`` instead: these take
the options as command-line words (``["--delta=2.0"]``)."""

from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

ProgressFn = Optional[Callable[[str, int, int], Any]]

class CubeData:
    nx: int
    ny: int
    nwave: int
    path: str
    object: Optional[str]
    redshift: Optional[float]
    bunit: Optional[str]
    medium: str
    wave: np.ndarray
    flux: np.ndarray
    ivar: np.ndarray
    good: np.ndarray
    wcs_cards: Dict[str, Any]

class MapData:
    cube: CubeData
    def write_maps_fits(self, path: str) -> None: ...
    def write(self, dir: str, force: bool = False, figure_format: str = "png") -> List[str]: ...
    def summary_json(self) -> str: ...
    pa_deg: Optional[float]
    redshift: Optional[float]

class FitData:
    def write_posterior_fits(self, path: str) -> None: ...
    def write_draws_fits(self, path: str) -> None: ...
    def write(self, dir: str, force: bool = False, figure_format: str = "png") -> List[str]: ...
    def summary_json(self) -> str: ...
    def edges(self) -> Dict[str, Any]: ...
    pa_deg: Optional[float]
    redshift: Optional[float]

def read_cube(path: str) -> CubeData: ...
def pair(
    wave: np.ndarray,
    flux_a: np.ndarray,
    ivar_a: np.ndarray,
    good_a: np.ndarray,
    flux_b: np.ndarray,
    ivar_b: np.ndarray,
    good_b: np.ndarray,
    argv: List[str],
    threads: Optional[int] = None,
    progress: ProgressFn = None,
) -> Dict[str, Any]: ...
def map(cube: CubeData, argv: List[str], threads: Optional[int] = None, progress: ProgressFn = None) -> MapData: ...
def fit(source: Any, argv: List[str], threads: Optional[int] = None, progress: ProgressFn = None) -> FitData: ...
def options(command: str) -> List[Tuple[str, str, Optional[str], bool]]: ...
def compare(
    map_dir: str,
    dap_maps: str,
    dap_cz: Optional[float] = None,
    snr: str = "dap",
    out: Optional[str] = None,
    force: bool = False,
) -> Tuple[str, str, List[str]]: ...
def version() -> str: ...
