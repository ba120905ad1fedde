"""Step responses of the closed-loop actuator: one (:func:`simulate`) or many (:func:`simulate_batch`).

Both run the Rodas5P kernel of :mod:`hsim.ode.rosenbrock` on the models of
:mod:`hsim.model.closed_loop`; ``simulate_batch`` runs all trajectories inside numba
(``prange``), each exactly as ``simulate`` would, so results do not depend on
the number of threads.

Array shapes (the one convention of hsim, also of :func:`hsim.solve` and the HDF5 files):
**time-major**, one row per output time, one column per state::

    Trajectory.x    (n_t, n_states)      tr.x[:, 0] is x_p(t); tr.x[-1] the final state
    Trajectory.u    (n_t,)
    BatchResult.x   (N, n_t, n_states)   b.x[i, :, 0] is x_p(t) of sample i
    BatchResult.u   (N, n_t)

scipy's ``solve_ivp`` returns the transpose, ``y`` of shape (n_states, n_t): there
``sol.y[0]`` is the first state over time, here ``tr.x[0]`` is the state at the first
time (use ``tr.x.T`` for scipy's layout, ``tr.x[:, 0]`` for x_p). Time-major is what
numpy (row-major) slicing, ``for row in tr.x``, pandas and the HDF5 files written by
h5py (C order, datasets ``x`` of shape (n_t, n_states)) use; MATLAB ``h5read`` and
Julia HDF5.jl show HDF5 arrays with the dimensions reversed, i.e. (n_states, n_t), the
state-major layout of MATLAB's ``lsim`` / ``ode45`` transposed. See docs/python-api.md.

Status: :attr:`Trajectory.status` is a :class:`hsim.ode.common.Status` (a string
enumeration: ``tr.status == "success"``); :attr:`BatchResult.status` holds the integer
codes (``b.statuses`` gives the members, ``b.success`` the mask).

Controllers: ``controller=`` takes anything :func:`hsim.model.controller.as_controller`
accepts (a :class:`Controller`, a static gain, python-control / scipy.signal systems,
``(num, den)`` tuples, ...); default the QFT controller of Eq. 53.

Default absolute tolerances (``atol=None``) are ``rtol`` times a scale per state:
1 mm for x_p, 1 cm/s for v_p, 1e5 Pa for pressures, 1 um for x_v, 1 mm/s for v_v,
and for each controller state the peak magnitude of its response to a 1 mm
error step over 1 s (so the controller states are weighted by what they do).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import functools
import math

import numpy as np

from hsim.metrics import RISE_TIME_LIMITS, SETTLING_TIME_THRESHOLD, control_step_info
from hsim.model import closed_loop as _m
from hsim.ode.common import GUARD_STOP, MAX_RTOL, MESSAGES, STATS_FIELDS, SUCCESS, Status, validate_rtol
from hsim.model.controller import Controller, as_controller, qft
from hsim.model.params import UNCERTAIN, UNITS, Params, nominal
from hsim.ode.solve import run_validated, solve_batch, validate_inputs, validate_max_steps

__all__ = ["simulate", "simulate_batch", "Trajectory", "BatchResult", "default_atol", "STATUS_NAMES", "Status",
           "validate_samples", "DEFAULT_N_EVAL"]

#: Status code -> name (a plain str: ``str(Status.from_code(code))``), for tables and file attributes.
STATUS_NAMES = {s.code: s.value for s in Status}
#: Default number of output points on [0, t_end].
DEFAULT_N_EVAL = 1001
_PLANT_SCALE = {"x_p": 1e-3, "v_p": 1e-2, "P_1": 1e5, "P_2": 1e5, "P_L": 1e5, "x_v": 1e-6, "v_v": 1e-3}
_STATS = STATS_FIELDS + ("clamped_steps",)


def _check_model(model):
    if model not in _m.MODELS:
        raise ValueError(f"`model` must be one of {sorted(_m.MODELS)}, got {model!r}")


def default_atol(model: str, controller, rtol: float) -> np.ndarray:
    """Absolute tolerance vector: ``rtol`` times the state scales of the module docstring."""
    _check_model(model)
    controller = as_controller(controller)
    plant = [_PLANT_SCALE[s] for s in _m.PLANT_STATES[model]]
    ctrl = _controller_scales(controller.A.tobytes(), controller.B.tobytes(), controller.order)
    return rtol * np.concatenate([plant, ctrl])


@functools.lru_cache(maxsize=64)
def _controller_scales(A_bytes, B_bytes, nc):
    """Peak |x_c,i| over 1 s of the response to a 1 mm error step (cached per realization).

    The response is sampled at 2001 points with the exact zero-order-hold discretization
    ``[[A dt, B dt], [0, 0]]`` -> expm, the algorithm and arithmetic of ``scipy.signal.step``
    (``lsim(..., interp=False)``), written out so that simulating does not import
    scipy.signal (about 0.5 s of start-up); the tests compare both bit for bit.
    """
    from scipy.linalg import expm  # numba's import of scipy.linalg.cython_blas has loaded scipy.linalg already
    A = np.frombuffer(A_bytes).reshape(nc, nc)
    B = np.frombuffer(B_bytes).reshape(nc, 1)
    t = np.linspace(0.0, 1.0, 2001)
    dt = t[1] - t[0]
    M = np.vstack([np.hstack([A * dt, B * dt]), np.zeros((1, nc + 1))])
    eMT = expm(M.T)
    Ad, Bd = eMT[:nc, :nc], eMT[nc:, :nc]
    x = np.zeros(nc)
    u = np.ones(1)
    peak = np.zeros(nc)
    for _ in range(1, t.size):
        x = x @ Ad + u @ Bd
        np.maximum(peak, np.abs(x), out=peak)
    ctrl = 1e-3 * peak
    return np.where(ctrl > 0, ctrl, 1e-12)


def _t_eval(t_end, t_eval):
    """Output times [s] of a batch: ``t_eval``, or a copy of the default grid on [0, t_end]."""
    t_end = _t_end(t_end)
    return _default_t_eval(t_end).copy() if t_eval is None else np.asarray(t_eval, dtype=float)


def _check_xpd(x_pd, params: Params):
    """``x_pd`` [m] (scalar or array) as a float array, every step finite and inside the stroke, else
    ``ValueError`` naming the first offending element."""
    x = np.asarray(x_pd, dtype=float)
    half = 0.5 * params.L
    bad = np.flatnonzero(~(np.abs(x.ravel()) < half))       # NaN fails the comparison
    if bad.size:
        i = int(bad[0])
        name = "`x_pd`" if x.ndim == 0 else f"`x_pd[{i}]`"
        raise ValueError(f"{name} = {float(x.ravel()[i])!r} [m]: every step must be finite and inside the stroke "
                         f"(-{half}, {half}) m")
    return x


def _u(x, x_pd, controller, model):
    """u_v = C_c x_c + D_c (x_pd - x_p) [V]; x (..., n_states)."""
    off = len(_m.PLANT_STATES[model])
    xc = x[..., off:]
    e = np.asarray(x_pd)[..., None] - x[..., 0] if np.ndim(x_pd) else x_pd - x[..., 0]
    return xc @ controller.C.ravel() + controller.D[0, 0] * e


@dataclass
class Trajectory:
    """One closed-loop step response (arrays time-major, see the module docstring).

    Attributes
    ----------
    t : (n_t,) ndarray               output times [s]
    x : (n_t, n_states) ndarray      states in :attr:`state_names` order (SI); ``x[:, 0]`` is x_p [m]
    u : (n_t,) ndarray               valve voltage u_v [V]
    status : Status                  a string: 'success', 'left-stroke', 'step-underflow', 'max-steps',
                                     'nonfinite' (``status.code``: the integer code)
    message : str
    stats : dict                     nsteps, nreject, nfev, njev, nlu, clamped_steps
    t_last : float                   time reached [s]
    x_last : (n_states,) ndarray     state at t_last (for 'left-stroke': the refused state)
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: Status
    message: str
    stats: dict
    t_last: float
    x_last: np.ndarray
    model: str
    x_pd: float
    params: Params
    controller: Controller
    rtol: float
    atol: np.ndarray
    state_names: tuple = field(default=())

    @property
    def success(self) -> bool:
        return self.status == Status.SUCCESS

    def step_info(self, SettlingTimeThreshold=SETTLING_TIME_THRESHOLD, RiseTimeLimits=RISE_TIME_LIMITS) -> dict:
        """Step-response characteristics of x_p against the commanded step x_pd, as python-control names them.

        Keys ``RiseTime`` [s], ``SettlingTime`` [s], ``SettlingMin`` [m], ``SettlingMax`` [m],
        ``Overshoot`` [%], ``Undershoot`` [%], ``Peak`` [m], ``PeakTime`` [s], ``SteadyStateValue`` [m]
        (= x_pd), with python-control's definitions on the output samples
        (:func:`hsim.metrics.control_step_info`; the same numbers as
        ``control.step_info(tr.x[:, 0], tr.t, None, tr.x_pd)``). A trajectory that did not reach
        t_end (``not tr.success``) has ``SettlingTime`` NaN: it was not seen to settle.
        ``SettlingTimeThreshold`` [-] in (0, 1), ``RiseTimeLimits`` [-] with 0 <= lo < hi <= 1.
        """
        info = control_step_info(self.t, self.x[:, 0], self.x_pd, SettlingTimeThreshold=SettlingTimeThreshold,
                                 RiseTimeLimits=RiseTimeLimits)
        if not self.success:
            info["SettlingTime"] = float("nan")
        return info

    def to_hdf5(self, path) -> None:
        """Write t, x, u with state names, parameters and tolerances as attributes (atomic)."""
        from hsim.io import write_trajectory
        # h5py writes only an exact str as a string attribute, not a str subclass such as Status
        write_trajectory(dataclasses.replace(self, status=str(self.status)), path)


def _message(code, base_msg, t_last, x_last, t_out, params, model):
    if code == GUARD_STOP:
        half = 0.5 * params.L
        last_out = f"; outputs end at t = {t_out:.6g} s" if t_out is not None else ""
        return (f"The piston left the stroke [-{half:g}, {half:g}] m or a chamber volume reached zero at "
                f"t = {t_last:.6g} s (x_p = {x_last[0]:.6g} m, v_p = {x_last[1]:.6g} m/s){last_out}.")
    return base_msg


def simulate(params: Params | None = None, x_pd: float = 0.04, t_end: float = 1.0, *, t_eval=None,
             model: str = "full", rtol: float = 1e-6, atol=None, controller=None,
             max_steps: int = 200_000) -> Trajectory:
    """Step response of the closed loop from rest (see :mod:`hsim.model.closed_loop` for the state order).

    Parameters
    ----------
    params : Params, optional
        Default :func:`hsim.model.params.nominal`.
    x_pd : float
        Position step [m], applied at t = 0.
    t_end : float
        Final time [s].
    t_eval : (n,) array_like, optional
        Output times [s]; default ``DEFAULT_N_EVAL`` points on [0, t_end].
    model : {"full", "reduced"}
        Eq. 52 (chamber pressures) or Eq. 11 (load pressure).
    rtol, atol :
        Tolerances; ``rtol`` [-] in [100 eps, 0.1) (:data:`hsim.ode.common.MAX_RTOL`), ``atol=None`` uses
        :func:`default_atol`.
    controller : optional
        Anything :func:`hsim.model.controller.as_controller` accepts: a :class:`Controller`, a static
        gain [V/m], a python-control or scipy.signal SISO system, ``(num, den)``, ...; default the QFT
        controller of Eq. 53.

    Returns
    -------
    Trajectory
        ``x`` of shape (n_t, n_states) (time-major), ``status`` a :class:`Status`.
    """
    params = nominal() if params is None else params
    if not isinstance(params, Params):
        raise ValueError(f"`params` must be a hsim.model.params.Params, got {type(params).__name__}")
    _check_model(model)
    controller = qft() if controller is None else as_controller(controller)
    x_pd = _check_xpd_scalar(x_pd, params)
    rtol = validate_rtol(rtol, upper=MAX_RTOL)
    rhs, jac, guard = _m.MODELS[model]
    y0 = _m.initial_state(model, params, controller.order)
    t1 = _t_end(t_end)
    if t_eval is None and atol is None:  # the common case: validated arrays from the caches
        t_eval, atol = _default_t_eval(t1), _default_atol_cached(model, controller, rtol)
        max_steps = validate_max_steps(max_steps)
    else:
        atol = default_atol(model, controller, rtol) if atol is None else atol
        _, _, _, t_eval, rtol, atol, max_steps, _, _ = validate_inputs(
            y0, (0.0, t1), _default_t_eval(t1) if t_eval is None else t_eval, rtol, atol, max_steps, None, None)
    sol = run_validated(rhs, jac, guard, y0, 0.0, t1, t_eval, _m.pack(params, controller, x_pd), rtol, atol, 0.0,
                        np.inf, max_steps, True, 4, True)
    stats = dict(sol.stats, clamped_steps=int(sol.counters[_m.COUNT_CLAMPED]))
    t_out = float(sol.t[-1]) if sol.t.size else None
    return Trajectory(t=sol.t, x=sol.y, u=_u(sol.y, x_pd, controller, model), status=Status.from_code(sol.status),
                      message=_message(sol.status, sol.message, sol.t_last, sol.y_last, t_out, params, model),
                      stats=stats, t_last=sol.t_last, x_last=sol.y_last, model=model, x_pd=x_pd, params=params,
                      controller=controller, rtol=float(rtol), atol=atol.copy(),
                      state_names=_m.state_names(model, controller.order))


def _t_end(t_end) -> float:
    try:
        t_end = float(t_end)
    except (TypeError, ValueError):
        raise ValueError(f"`t_end` must be a positive finite time [s], got {t_end!r}") from None
    if not (math.isfinite(t_end) and t_end > 0):
        raise ValueError(f"`t_end` must be a positive finite time [s], got {t_end!r}")
    return t_end


def _check_xpd_scalar(x_pd, params: Params) -> float:
    try:
        x = float(x_pd)
    except (TypeError, ValueError):
        raise ValueError(f"`x_pd` must be a finite number [m], got {x_pd!r}") from None
    half = 0.5 * params.L
    if not math.isfinite(x):
        raise ValueError(f"`x_pd` must be finite [m], got {x_pd!r}")
    if not abs(x) < half:
        raise ValueError(f"`x_pd` must lie inside the stroke (-{half}, {half}) [m], got {x_pd!r}")
    return x


@functools.lru_cache(maxsize=16)
def _default_t_eval(t_end: float) -> np.ndarray:
    """``DEFAULT_N_EVAL`` points on [0, t_end] [s]; shared: never handed out (results copy it)."""
    return np.linspace(0.0, t_end, DEFAULT_N_EVAL)


@functools.lru_cache(maxsize=64)
def _default_atol_cached(model: str, controller: Controller, rtol: float) -> np.ndarray:
    """:func:`default_atol`, shared: never handed out (results copy it)."""
    return np.ascontiguousarray(default_atol(model, controller, rtol))


# ---- batches ------------------------------------------------------------------

def validate_samples(samples, base: Params) -> tuple[dict[str, np.ndarray], int]:
    """Check a mapping name -> (N,) array against the rules of :class:`Params`, vectorized.

    Raises ``ValueError`` naming the array, the first offending index, its value,
    the unit and the rule.
    """
    from hsim.model.params import _NONNEGATIVE, _POSITIVE
    if not hasattr(samples, "keys") or len(samples) == 0:
        raise ValueError("`samples` must be a non-empty mapping from names in UNCERTAIN to arrays")
    out, n = {}, None
    for name in samples:
        if name not in UNCERTAIN:
            raise ValueError(f"unknown sample name `{name}`; expected names in {UNCERTAIN}")
        arr = np.ascontiguousarray(samples[name], dtype=float)
        if arr.ndim != 1:
            raise ValueError(f"`samples['{name}']` must be 1-D, got shape {arr.shape}")
        if n is None:
            n = arr.size
        elif arr.size != n:
            raise ValueError(f"`samples['{name}']` has length {arr.size}, expected {n} like the others")
        bad = ~np.isfinite(arr)
        rule = "finite"
        if not bad.any() and name in _POSITIVE:
            bad, rule = ~(arr > 0), "positive"
        if not bad.any() and name in _NONNEGATIVE:
            bad, rule = ~(arr >= 0), "non-negative"
        if not bad.any() and name == "Ps":
            bad, rule = ~(arr > base.Pr), f"greater than Pr = {base.Pr!r}"
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"`samples['{name}'][{i}]` must be {rule} [{UNITS[name]}], got {float(arr[i])!r}")
        out[name] = arr
    if n == 0:
        raise ValueError("`samples` arrays are empty")
    return out, n


@dataclass
class BatchResult:
    """Step responses of N parameter samples (arrays time-major per sample, see the module docstring).

    Attributes
    ----------
    t : (n_t,) ndarray                 output times [s]
    x : (N, n_t, n_states) ndarray     states; rows after an early stop are NaN (see ``n_out``)
    u : (N, n_t) ndarray               valve voltage [V]
    status : (N,) int ndarray          :class:`Status` codes (``statuses``: the members; ``success``: the mask)
    n_out : (N,) int ndarray           number of valid output rows
    t_last : (N,) ndarray              time reached [s]
    x_last : (N, n_states) ndarray     state at t_last
    stats : (N, 6) int ndarray         columns ``stats_fields``
    samples : dict name -> (N,)        the uncertain parameter values
    x_pd : (N,) ndarray                steps [m]
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    status: np.ndarray
    n_out: np.ndarray
    t_last: np.ndarray
    x_last: np.ndarray
    stats: np.ndarray
    samples: dict
    x_pd: np.ndarray
    model: str
    base: Params
    controller: Controller
    rtol: float
    atol: np.ndarray
    state_names: tuple
    stats_fields: tuple = _STATS

    def __len__(self):
        return self.status.size

    @property
    def statuses(self) -> np.ndarray:
        """(N,) object array of :class:`Status` members (``b.statuses == "success"`` compares names)."""
        return Status.array(self.status)

    @property
    def success(self) -> np.ndarray:
        """(N,) bool: the trajectory reached t_end."""
        return self.status == SUCCESS

    def params(self, i: int) -> Params:
        return dataclasses.replace(self.base, **{k: float(v[i]) for k, v in self.samples.items()})

    def trajectory(self, i: int) -> Trajectory:
        """Trajectory ``i`` as a :class:`Trajectory` (valid rows only)."""
        n = int(self.n_out[i])
        code = int(self.status[i])
        p = self.params(i)
        t_out = float(self.t[n - 1]) if n else None
        return Trajectory(t=self.t[:n], x=self.x[i, :n], u=self.u[i, :n], status=Status.from_code(code),
                          message=_message(code, MESSAGES[code], self.t_last[i], self.x_last[i], t_out, p, self.model),
                          stats=dict(zip(self.stats_fields, (int(s) for s in self.stats[i]))),
                          t_last=float(self.t_last[i]), x_last=self.x_last[i], model=self.model,
                          x_pd=float(self.x_pd[i]), params=p, controller=self.controller, rtol=self.rtol,
                          atol=self.atol, state_names=self.state_names)


def pack_batch(samples: dict, n: int, x_pd: np.ndarray, base: Params, controller: Controller) -> np.ndarray:
    """(N, k) parameter matrix: ``pack(base)`` with the sampled columns and x_pd replaced."""
    P = np.tile(_m.pack(base, controller, 0.0), (n, 1))
    for name, arr in samples.items():
        P[:, _m._FIELDS.index(name)] = arr
    P[:, _m.IXPD] = x_pd
    return np.ascontiguousarray(P)


def simulate_batch(samples, x_pd, t_end: float = 1.0, *, t_eval=None, model: str = "full", rtol: float = 1e-6,
                   atol=None, base: Params | None = None, controller=None,
                   max_steps: int = 200_000) -> BatchResult:
    """Step responses for N parameter samples, in parallel on all cores.

    Parameters
    ----------
    samples : mapping name -> (N,) array_like
        Values of names in :data:`hsim.model.params.UNCERTAIN` (SI); other parameters from ``base``.
    x_pd : float or (N,) array_like
        Steps [m].
    t_end, t_eval, model, rtol, atol, controller : as in :func:`simulate`.
    base : Params, optional
        Default nominal.

    Returns
    -------
    BatchResult
        ``x`` of shape (N, n_t, n_states), ``status`` the (N,) integer :class:`Status` codes.
    """
    base = nominal() if base is None else base
    _check_model(model)
    controller = qft() if controller is None else as_controller(controller)
    samples, n = validate_samples(samples, base)
    x_pd = _check_xpd(x_pd, base)
    if x_pd.ndim == 0:
        x_pd = np.full(n, float(x_pd))
    if x_pd.shape != (n,):
        raise ValueError(f"`x_pd` must be a scalar or have shape ({n},), got shape {x_pd.shape}")
    t_eval = _t_eval(t_end, t_eval)
    rtol = validate_rtol(rtol, upper=MAX_RTOL)
    atol = default_atol(model, controller, rtol) if atol is None else atol
    rhs, jac, guard = _m.MODELS[model]
    P = pack_batch(samples, n, x_pd, base, controller)
    Y0 = np.tile(_m.initial_state(model, base, controller.order), (n, 1))
    if model == "full" and "Ps" in samples:
        Y0[:, 2] = Y0[:, 3] = 0.5 * (samples["Ps"] + base.Pr)
    out = solve_batch(rhs, jac, Y0, (0.0, float(t_end)), P, t_eval=t_eval, rtol=rtol, atol=atol, guard=guard,
                      max_steps=max_steps, autonomous=True, specialize=True)
    stats = np.concatenate([out["stats"], out["counters"][:, _m.COUNT_CLAMPED:_m.COUNT_CLAMPED + 1]], axis=1)
    x = out["y"]
    return BatchResult(t=t_eval, x=x, u=_u(x, x_pd, controller, model), status=out["status"], n_out=out["n_out"],
                       t_last=out["t_last"], x_last=out["y_last"], stats=stats, samples=samples, x_pd=x_pd,
                       model=model, base=base, controller=controller, rtol=float(rtol),
                       atol=np.broadcast_to(np.asarray(atol, float), (Y0.shape[1],)).copy(),
                       state_names=_m.state_names(model, controller.order))
