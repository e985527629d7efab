"""A velmap fit examined with ArviZ, as in a notebook: map a cube, fit it, then
``az.summary``, ``az.plot_trace`` and ``az.plot_rank`` on the velocities that mix worst.

    velmap simulate --mock paper-2d --seed 1 --out m2d       # or any MaNGA LOGCUBE
    python examples/arviz_fit.py m2d/cube.fits --out arviz-out

Needs ``pip install .`` (velmap) and ArviZ 1.x (``pip install "arviz>=1"``, Python >= 3.12;
on Python 3.11 its parts ``arviz-base arviz-stats arviz-plots`` give the same functions).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

import velmap


def arviz():
    """ArviZ 1.x, or its parts under one name on Python 3.11."""
    try:
        import arviz as az

        if int(az.__version__.split(".")[0]) >= 1:
            return az
    except ImportError:
        pass
    import types

    import arviz_base
    import arviz_plots
    import arviz_stats

    az = types.SimpleNamespace()
    for mod in (arviz_base, arviz_stats, arviz_plots):
        for k in dir(mod):
            if not k.startswith("_"):
                setattr(az, k, getattr(mod, k))
    return az


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("cube", help="a cube velmap reads (e.g. m2d/cube.fits)")
    p.add_argument("--out", default="arviz-out", help="directory for the figures")
    p.add_argument("--draws", type=int, default=None, help="draws per chain (velmap's default)")
    p.add_argument("--tune", type=int, default=None, help="tuning iterations (velmap's default)")
    p.add_argument("--worst", type=int, default=4, help="velocities to plot (largest R-hat)")
    a = p.parse_args(argv)
    az = arviz()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    cube = velmap.read_cube(a.cube)
    m = velmap.map(cube, progress=True)
    print(f"map: {int((m.mask == 0).sum())} spaxels with a velocity, reference {m.reference}")
    fit = velmap.fit(m, draws=a.draws, tune=a.tune, progress=True)
    dt = fit.to_datatree()

    summary = az.summary(dt, var_names=["velocity"])
    print(summary.sort_values("r_hat", ascending=False).head(10).to_string())
    div = int(dt["sample_stats"]["diverging"].sum())
    print(f"divergences: {div}; max R-hat {summary['r_hat'].max():.4f}; "
          f"min bulk ESS {summary['ess_bulk'].min():.0f}")

    # The velocities that mix worst (largest R-hat), by spaxel index.
    rhat = az.rhat(dt, var_names=["velocity"])["velocity"].values
    worst = [int(k) for k in np.argsort(np.nan_to_num(rhat, nan=0.0))[::-1][: a.worst]]
    coords = {"spaxel": worst}
    import matplotlib

    matplotlib.use("Agg")
    for name, plot in (("trace", az.plot_trace), ("rank", az.plot_rank)):
        pc = plot(dt, var_names=["velocity"], coords=coords)
        pc.savefig(out / f"{name}.png")
        print(f"wrote {out / f'{name}.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
