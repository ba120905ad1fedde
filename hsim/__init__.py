"""hsim: numba-JIT stiff simulation of a valve-controlled hydraulic actuator under QFT control.

Public API: :func:`simulate`, :func:`simulate_batch`, :func:`solve`, :func:`solve_batch`,
:mod:`hsim.model.params`, :class:`hsim.model.controller.Controller`, :func:`hsim.model.controller.qft`.
"""
from hsim.model import params
from hsim.model.controller import Controller, qft
from hsim.simulate import BatchResult, Trajectory, simulate, simulate_batch
from hsim.ode.solve import Solution, solve, solve_batch

__all__ = ["params", "Controller", "qft", "simulate", "simulate_batch", "Trajectory", "BatchResult",
           "solve", "solve_batch", "Solution"]
