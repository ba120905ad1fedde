"""hsim: numba-JIT stiff simulation of a valve-controlled hydraulic actuator under QFT control.

Public API: :func:`simulate`, :func:`simulate_batch`, :class:`Trajectory`, :class:`BatchResult`,
:class:`Status`, :func:`monte_carlo`, :class:`MonteCarloResult`, :func:`solve`, :func:`solve_batch`,
:class:`Solution`, :mod:`params` (Table 3 in SI units), :class:`Controller`, :func:`as_controller`
(python-control / scipy.signal systems, static gains, ...), :func:`qft` (Eq. 53).
docs/python-api.md shows them in use, with the conventions: arrays are time-major
(``x[t_index, state_index]``, the transpose of scipy's ``solve_ivp``) and statuses are
:class:`Status` strings (integer codes in arrays).

The names are resolved on first use (PEP 562), so importing a part of the library, e.g.
``hsim.model`` from the certificates, does not load the integrator or the simulation layer.
"""
import importlib

#: public name -> (module, attribute or None for the module itself)
_PUBLIC = {
    "params": ("hsim.model.params", None),
    "Controller": ("hsim.model.controller", "Controller"),
    "qft": ("hsim.model.controller", "qft"),
    "as_controller": ("hsim.model.controller", "as_controller"),
    "Status": ("hsim.ode.common", "Status"),
    "monte_carlo": ("hsim.ensemble.api", "monte_carlo"),
    "MonteCarloResult": ("hsim.ensemble.api", "MonteCarloResult"),
    "simulate": ("hsim.simulation", "simulate"),
    "simulate_batch": ("hsim.simulation", "simulate_batch"),
    "Trajectory": ("hsim.simulation", "Trajectory"),
    "BatchResult": ("hsim.simulation", "BatchResult"),
    "solve": ("hsim.ode.solve", "solve"),
    "solve_batch": ("hsim.ode.solve", "solve_batch"),
    "Solution": ("hsim.ode.solve", "Solution"),
}

__all__ = list(_PUBLIC)


def __getattr__(name):
    try:
        module, attr = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'hsim' has no attribute {name!r}") from None
    mod = importlib.import_module(module)
    value = mod if attr is None else getattr(mod, attr)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
