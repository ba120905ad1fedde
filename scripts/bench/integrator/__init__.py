"""Work-precision and throughput benchmark of hsim's Rodas5P kernel, all solvers in one run.

Usage::

    .venv/bin/python -m scripts.bench.integrator [--quick] [--out runs/bench] [--skip a,pure,b,compile,breakdown]

Writes ``<out>/integrator.json`` (every raw number, machine and version facts) and
``<out>/integrator.md`` (the markdown tables, also printed).

What is measured, and how
-------------------------
The machine is shared and noisy, so solvers are compared only *within this run*:
every timing is a median over rounds, and in each round every solver of a group
runs once, in a rotated order (:func:`scripts.bench.common.interleaved`); ratios are
medians of per-round ratios. One warm-up call per solver (JIT compilation,
dispatcher specialisation) is excluded. Fast calls are batched so one timing
sample lasts at least ``target`` seconds.

**Problem A** - the nominal closed-loop step: full model (Eq. 52, 9 states),
nominal parameters, QFT controller, ``x_pd = 0.04 m`` from rest, ``t in [0, 1] s``.

* Reference: scipy ``solve_ivp(method="Radau", rtol=1e-11,
  atol=default_atol(rtol=1e-11))`` with the analytic Jacobian, cross-checked
  against hsim's own solver at the same tolerances (their difference is reported).
* Error measures, against the reference: (1) final time ``|x_p(1) - x_p,ref(1)| / x_pd``;
  (2) final time ``max_i |y_i(1) - y_ref,i(1)| / scale_i``; (3) the same scaled
  maximum over a uniform output grid on [0, 1] s, where
  ``scale = default_atol(model, controller, rtol) / rtol`` = 1 mm, 1 cm/s, 1e5 Pa,
  1e5 Pa, 1 um, 1 mm/s and the controller-state scales (rtol independent).
  The system has settled by t = 1 s, so (3) is the more telling measure.
* Solvers, each for every rtol of the sweep with ``atol = default_atol(rtol)``:

  - ``ours-kernel``: :func:`hsim.ode.rosenbrock.integrate` (the kernel that
    :func:`hsim.ode.solve.solve` calls) with preallocated arrays: the integrator alone;
  - ``ours-solve``: :func:`hsim.ode.solve.solve` with ``MODELS["full"]``,
    ``autonomous=True``, ``t_eval=[1.0]`` (adds argument validation);
  - ``simulate``: ``hsim.simulate(x_pd=0.04, rtol=rtol)`` end to end, as a user
    calls it (default 1001 outputs, default atol, nominal params, QFT built per call);
  - ``numbalsoda``: numbalsoda's LSODA (C++ port of ODEPACK LSODA; it has no
    Jacobian input, so it builds the Jacobian by finite differences, jt = 2).
    Its rhs is a ``numba.cfunc`` that calls :func:`hsim.model.closed_loop.full_rhs`.
    numbalsoda takes a *scalar* atol only, so it integrates ``u = y / scale`` with
    ``atol = rtol``: its error weights ``rtol |u_i| + rtol`` are exactly
    ``(rtol |y_i| + default_atol_i) / scale_i``, the same per-component
    tolerances as everyone else. Work arrays for the cfunc live in the
    per-trajectory data vector (no allocation per rhs call, thread-safe);
  - ``scipy-LSODA`` / ``scipy-Radau`` / ``scipy-BDF``: ``scipy.integrate.solve_ivp``
    with a Python rhs that wraps the numba ``full_rhs`` (one fresh output array per
    call: scipy keeps references to returned arrays, so reusing one buffer would
    corrupt its state) and the analytic ``full_jac`` via ``jac=``. Timed with
    ``t_eval=[1.0]``; step counts from an untimed run with ``t_eval=None``.

  Counters: steps (rejected), rhs calls, Jacobians; numbalsoda's rhs calls are
  counted in the cfunc.
* Equal accuracy: log-log interpolation of each solver's (error, time) curve at
  the errors ours reaches at each rtol (no extrapolation).

**Problem B** - N samples uniform over ``ranges("table3")`` (``numpy.random.default_rng(seed)``,
one ``uniform(lo, hi, N)`` per name in :data:`hsim.model.params.UNCERTAIN` order),
``x_pd = 0.04 m``, 1 s, rtol = 1e-6, default atol: ours via ``solve_batch`` (one
output, t = 1 s) and ``simulate_batch`` (end to end, 1001 outputs) with numba
threads = 1 and 2; numbalsoda in an ``njit`` loop (1 thread) and a ``prange``
loop (2 threads; thread safety checked by comparing to the serial results
bit for bit), also at the rtol where it matches ours' problem-A accuracy; scipy
LSODA on the first few samples, extrapolated per trajectory. Accuracy of every
batch: final-state scaled error against ours at rtol = 1e-10.

**Compile time / caching** - fresh subprocesses (``sys.executable -c``) timing
``import hsim`` and the first ``simulate()``: once with ``NUMBA_CACHE_DIR`` pointed
at an empty temporary directory (first-ever compile), then twice more with the
same directory (numba's on-disk cache). Plus the import time of the dependencies
alone and ``python -X importtime`` of ``import hsim`` with a warm cache.

**Per-step cost** - njit micro-loops over hsim's own kernels (rhs, Jacobian,
W = I/(h gamma) - J with LU, one LU solve) at a mid-transient state, combined
with ours' counters at rtol = 1e-6 to split the kernel's time per step.

Layout: :mod:`.problems` (settings, problems A and B, error measures), :mod:`.solvers` (the
solvers of problem A, numbalsoda), :mod:`.sweep` (problem A), :mod:`.batch` (problem B),
:mod:`.startup` (compile time, plain-Python scipy), :mod:`.breakdown` (per-step cost),
:mod:`.render` (the markdown report), :mod:`.__main__` (the command).
"""
