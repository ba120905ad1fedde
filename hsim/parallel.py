"""One way to get a Dask client: a quiet local cluster, or an existing scheduler, closed cleanly.

:func:`local_client` is the only place that starts a ``dask.distributed.LocalCluster``
(``hsim mc --workers``; ``certify cover`` uses it as well). The cluster has

* no dashboard (``dashboard_address=None``), and the scheduler's remaining HTTP server
  (health routes) on a random localhost port instead of 8787 (dask/distributed#7207),
  so no "Port 8787 is already in use" warnings when several clusters run at once;
* one thread per worker process (``threads_per_worker=1``): the numba kernels and
  the LMI solves are single-threaded inside a worker, parallel across workers;
* quiet logging (``silence_logs``: only errors from ``distributed``), and worker
  processes that ignore SIGINT (:func:`dask_setup`): a Ctrl-C reaches the whole process
  group, but only the owning process acts on it (no traceback per worker);
* an orderly shutdown, also after an exception or Ctrl-C: the client's futures are
  cancelled (no queued task starts), the workers are given up to ``close_timeout``
  seconds to finish the task they are running (a thread cannot be interrupted), then
  the client and the cluster are closed, so the workers exit by themselves instead of
  being killed ("Worker process still alive after 4.0 seconds, killing").
"""
from __future__ import annotations

import logging
import math
import operator
import time
from contextlib import contextmanager

__all__ = ["local_client", "dask_setup", "CLOSE_TIMEOUT"]

#: Time the workers are given on exit to finish a running task before the cluster is closed [s].
CLOSE_TIMEOUT = 60.0


@contextmanager
def local_client(workers: int | None = None, *, scheduler: str | None = None, close_timeout: float = CLOSE_TIMEOUT,
                 silence_logs: int = logging.ERROR):
    """Yield a ``dask.distributed.Client``; close it (and the cluster it started) on exit.

    Parameters
    ----------
    workers : int, optional
        Worker processes of a new ``LocalCluster`` on 127.0.0.1 (integer >= 1). Ignored
        if ``scheduler`` is given.
    scheduler : str, optional
        Address of an existing scheduler (e.g. ``"tcp://127.0.0.1:8786"``): the client
        connects to it and, on exit, only the client is closed (the cluster is not ours).
    close_timeout : float
        Time [s] the workers are given on exit to finish the task they are running
        (positive, finite); the client and the cluster are then closed.
    silence_logs : int
        Level below which ``distributed`` log records are dropped (default ``logging.ERROR``).

    Raises
    ------
    ValueError
        ``workers`` not an integer >= 1 (without ``scheduler``), or a bad ``close_timeout``.
    """
    if not (isinstance(close_timeout, (int, float)) and math.isfinite(close_timeout) and close_timeout > 0):
        raise ValueError(f"`close_timeout` must be a positive finite time [s], got {close_timeout!r}")
    from distributed import Client, LocalCluster
    if scheduler is not None:
        client = Client(scheduler)
        try:
            yield client
        finally:
            try:
                _cancel_all(client)
            finally:
                client.close(timeout=close_timeout)
        return
    try:
        n = operator.index(workers)
    except TypeError:
        n = 0
    if isinstance(workers, bool) or n < 1:
        raise ValueError(f"`workers` must be an integer >= 1 [worker processes], got {workers!r}")
    # dashboard_address=None alone still binds the scheduler's HTTP server (health routes) to port 8787 and
    # warns when it is taken (dask/distributed#7207): give that server a random localhost port instead
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=silence_logs,
                           scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                           preload=[__name__])      # dask_setup below: workers ignore Ctrl-C
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            try:
                _cancel_all(client)
                _wait_idle(client, close_timeout)
                _quiet_teardown(client)
            finally:
                client.close(timeout=close_timeout)
    finally:
        try:
            # idle workers exit within seconds; the margin covers a slow machine
            cluster.close(timeout=close_timeout + 30.0)
        except TimeoutError:   # still closing: the worker processes are daemons of this process
            pass


def dask_setup(worker) -> None:
    """Worker preload (``preload=["hsim.parallel"]``): the worker process ignores SIGINT.

    Ctrl-C in a terminal signals the whole process group; the worker processes would die
    with a KeyboardInterrupt traceback each. The process that owns the cluster handles
    the interrupt and shuts its workers down in order (:func:`local_client`)."""
    import signal
    import threading
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _quiet_worker_logs() -> None:
    """In a worker process: drop ``distributed`` log records below CRITICAL from now on."""
    for name in ("distributed", "distributed.worker", "distributed.core", "distributed.comm", "distributed.nanny"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _quiet_teardown(client) -> None:
    """Before our cluster closes (its work done or cancelled): a worker whose heartbeat meets the closing
    scheduler logs a connection traceback at ERROR (seen once in a main-job run, 2026-12-25); that is the
    shutdown, not a failure, so the workers' ``distributed`` logs are raised to CRITICAL first."""
    try:
        client.run(_quiet_worker_logs)
    except Exception:      # a worker already gone: it logs nothing more
        pass


def _cancel_all(client) -> None:
    """Cancel every future of this client (queued tasks never start; results are released)."""
    from distributed import Future
    keys = list(client.futures)
    if keys:
        client.cancel([Future(k, client) for k in keys])


def _busy(dask_worker) -> int:
    """Tasks occupying a thread of this worker (cancelled ones included: a thread cannot be interrupted)."""
    return len(dask_worker.state.all_running_tasks)


def _wait_idle(client, timeout: float) -> None:
    """Wait (at most ``timeout`` [s]) until no worker of our cluster is still running a task, so that the
    workers exit by themselves when the cluster closes instead of being killed."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            busy = client.run(_busy)
        except Exception:      # a worker already gone: nothing to wait for
            return
        if not any(busy.values()):
            return
        time.sleep(0.05)
