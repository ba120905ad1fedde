"""``hsim.monte_carlo``: a recorded, resumable Monte Carlo run from Python, and its results as one object."""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hsim.ensemble.config import STEPS, MCConfig
from hsim.ensemble.files import load_results
from hsim.ensemble.kernel import METRICS, VERDICTS
from hsim.ensemble.runner import run
from hsim.model.params import RANGE_SETS
from hsim.model.params import ranges as _box
from hsim.ode.common import Status

__all__ = ["monte_carlo", "MonteCarloResult"]


@dataclass(frozen=True, repr=False)
class MonteCarloResult:
    """The results of :func:`monte_carlo` (read back from the file it wrote).

    Attributes
    ----------
    path : Path                 the consolidated result file (HDF5; :func:`hsim.ensemble.load_results`)
    config : MCConfig           the configuration (seed, ranges, controller, ...), as recorded
    summary : dict              verdict and status counts, seed, timings (what ``hsim mc --json`` prints)
    verdict : (M,) str ndarray  per-trajectory verdict, one of :data:`hsim.ensemble.VERDICTS`
    status : (M,) int ndarray   per-trajectory :class:`hsim.Status` codes (``statuses``: the members)
    metrics : dict              name -> (M,) array, the columns of :data:`hsim.ensemble.METRICS`
                                (``metric_units`` gives their SI units)
    samples : dict              name -> (M,) parameter values [SI]
    x_pd : (M,) ndarray         steps [m]
    data : dict                 everything in the file (decimated trajectories ``traj``, ``exit_time``, ...)

    Trajectory i is sample ``{k: v[i] for k, v in samples.items()}`` with step ``x_pd[i]``
    (box corners first, then the random samples; :mod:`hsim.ensemble.design`).
    """

    path: Path
    config: MCConfig
    summary: dict
    verdict: np.ndarray
    status: np.ndarray
    metrics: dict
    samples: dict
    x_pd: np.ndarray
    data: dict

    #: SI unit of every metric.
    metric_units = {m.name: m.unit for m in METRICS}

    @property
    def verdicts(self) -> dict:
        """Verdict name -> number of trajectories."""
        return dict(self.summary["verdicts"])

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def statuses(self) -> np.ndarray:
        """(M,) object array of :class:`hsim.Status` members."""
        return Status.array(self.status)

    def __len__(self):
        return self.x_pd.size

    def __repr__(self):
        return (f"MonteCarloResult(path={str(self.path)!r}, n_trajectories={len(self)}, seed={self.seed}, "
                f"verdicts={self.verdicts})")


def monte_carlo(ranges="table3", n: int = 2000, *, seed: int, out, steps=STEPS, controller=None, base=None,
                certificates=None, workers: int = 0, method: str = "sobol", corners: bool = True,
                t_end: float = 1.0, n_eval: int = 1001, rtol: float = 1e-6, model: str = "full",
                max_steps: int = 200_000, chunk: int = 1024, store: int = 40, decimate: int = 5, scheduler=None,
                progress: bool = False, force: bool = False) -> MonteCarloResult:
    """Run (or resume) a Monte Carlo ensemble and return its results; the run is recorded in ``out``.

    ``n`` random parameter samples of the box ``ranges`` (plus its corners if ``corners``), each
    crossed with every step of ``steps`` [m], simulated from rest for ``t_end`` [s] and checked
    (step metrics, envelope, and the Lyapunov cross-check where ``certificates`` cover the
    parameters). The same call on the same ``out`` resumes an interrupted run; results do not
    depend on ``workers``, ``chunk`` or the number of threads. Built on
    :func:`hsim.ensemble.run` and :func:`hsim.ensemble.load_results`.

    Parameters
    ----------
    ranges : str, path or mapping
        ``"table3"`` (default), ``"table4"``, a mapping name -> (lo, hi) [SI] (names it omits are
        fixed at ``base``), or a run configuration (TOML) whose ``[params]`` give ``base``,
        ``[ranges]`` the box and ``[controller]`` (optional) the controller
        (:meth:`MCConfig.from_toml`; ``base`` must not be given then).
    n : int
        Random samples (>= 0; >= 1 without corners).
    seed : int
        Required (>= 0), recorded in the file and the summary.
    out : path
        ``X.h5`` (work files in ``X.parts/``) or a directory (``D/mc.h5``). An existing run of
        another configuration is refused unless ``force``.
    steps : sequence of float
        Steps x_pd [m], non-zero and inside the stroke; default Fig. 2's (0.02, 0.03, 0.04).
    controller : optional
        Anything :func:`hsim.model.controller.as_controller` accepts (a static gain [V/m],
        python-control / scipy.signal SISO systems, ``(num, den)``, ...); default Eq. 53.
    base : Params, optional
        Fixed parameters (default nominal).
    certificates : optional
        A certificate set: any object with the methods ``check_loop(base, controller)``,
        ``describe()`` and ``lookup(theta)`` of :mod:`hsim.ensemble.certificates` (the
        application's is ``certify.lookup.CertificateSet.from_paths([...])``; hsim itself never
        reads certificate files, paths are refused). It must describe the simulated loop (same
        fixed parameters, the 3-state controller it records), else ``ValueError`` before anything
        is written. Without it every trajectory is ``uncertified`` and any controller may be used.
    workers : int
        Local Dask worker processes; 0 (default): numba threads in this process.
    method, corners, t_end, n_eval, rtol, model, max_steps, chunk, store, decimate :
        As :class:`MCConfig` (sampling 'sobol' | 'lhs' | 'uniform', output points, tolerance
        ``rtol`` [-] in [100 eps, 0.1), 'full' (Eq. 52) | 'reduced' (Eq. 11), ...).
    scheduler : str, optional
        Address of a running Dask scheduler.
    progress : bool
        Show a progress bar (stderr).
    force : bool
        Replace the results of another configuration in ``out``.

    Returns
    -------
    MonteCarloResult
        Verdict counts (``.verdicts``), per-trajectory ``.verdict`` / ``.status``, ``.metrics`` by
        name, ``.path``, ``.config``.

    Raises
    ------
    ValueError
        A bad field (named, with its value and rule), certificates of another loop, an output that
        would overwrite an input or another run's results; all before anything is written.
    """
    fields = dict(n=n, seed=seed, steps=tuple(steps), method=method, corners=corners, t_end=t_end, n_eval=n_eval,
                  rtol=rtol, model=model, max_steps=max_steps, chunk=chunk, store=store, decimate=decimate,
                  controller=controller)
    if isinstance(ranges, (str, os.PathLike)) and str(ranges) not in RANGE_SETS and (
            Path(ranges).suffix == ".toml" or Path(ranges).exists()):      # a file, as hsim.params.ranges reads it
        if base is not None:
            raise ValueError(f"`base` comes from the [params] table of the run configuration {str(ranges)!r}; do "
                             "not pass it as well")
        cfg = MCConfig.from_toml(ranges, **fields)
    else:
        cfg = MCConfig(ranges=_box(ranges, base=base), range_spec=ranges if isinstance(ranges, str) else "mapping",
                       **({} if base is None else {"base": base}), **fields)
    summary = run(cfg, out, certificates=certificates, scheduler=scheduler, workers=workers or None,
                  progress=progress, force=force)
    data = load_results(summary["out"])
    metrics = {name: np.ascontiguousarray(col) for name, col in zip(data["metric_names"], data["metrics"].T)}
    return MonteCarloResult(path=Path(summary["out"]), config=cfg, summary=summary,
                            verdict=np.asarray(VERDICTS)[data["verdict"]], status=data["status"], metrics=metrics,
                            samples=data["samples"], x_pd=data["x_pd"], data=data)
