"""Fixtures of the Python tests: a small mock galaxy with known truth, its map and its fit.

The mock is made by the ``velmap`` binary (``velmap simulate``) from
``python/tests/data/small-2d.toml``: the binary is ``$VELMAP_BIN``, else the repository's
``target/release/velmap`` (``cargo build --release``), else ``velmap`` on the PATH.
"""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "data"

# Small but real sampler settings: 4 chains so that R-hat and ESS are meaningful.
FIT_OPTS = dict(chains=4, tune=300, draws=300, seed=3)


def velmap_bin() -> str:
    for c in (os.environ.get("VELMAP_BIN"), REPO / "target" / "release" / "velmap"):
        if c and Path(c).is_file():
            return str(c)
    found = shutil.which("velmap")
    if found:
        return found
    pytest.fail("no velmap binary: build it (cargo build --release) or set VELMAP_BIN")


@pytest.fixture(scope="session")
def small_mock(tmp_path_factory) -> Path:
    """Directory with cube.fits, truth.fits and mock.json of the small mock (seed 1)."""
    out = tmp_path_factory.mktemp("small-2d")
    subprocess.run(
        [velmap_bin(), "simulate", "--mock", str(DATA / "small-2d.toml"), "--seed", "1",
         "--out", str(out), "--force"],
        check=True, capture_output=True, timeout=300,
    )
    return out


@pytest.fixture(scope="session")
def cube(small_mock):
    import velmap

    return velmap.read_cube(small_mock / "cube.fits")


@pytest.fixture(scope="session")
def truth(small_mock):
    """The true velocity map [y, x], km/s (the mock's frame: 0 at the galaxy centre)."""
    from astropy.io import fits

    with fits.open(small_mock / "truth.fits") as h:
        return np.asarray(h["TRUE_VEL"].data, dtype=np.float64)


@pytest.fixture(scope="session")
def local_map(cube):
    import velmap

    return velmap.map(cube, threads=2)


@pytest.fixture(scope="session")
def fit_result(local_map):
    import velmap

    return velmap.fit(local_map, threads=2, **FIT_OPTS)


@pytest.fixture(scope="session")
def az():
    """ArviZ 1.x (``import arviz``), or on Python 3.11 its parts (arviz_stats, arviz_base),
    which are the same functions."""
    try:
        import arviz

        if int(arviz.__version__.split(".")[0]) >= 1:
            return arviz
    except ImportError:
        pass
    import types

    import arviz_base
    import arviz_stats

    ns = types.SimpleNamespace()
    for mod in (arviz_base, arviz_stats):
        for k in dir(mod):
            if not k.startswith("_"):
                setattr(ns, k, getattr(mod, k))
    return ns
