"""HDF5 output of trajectories, written atomically (temporary file + rename); output-path safety.

* :func:`atomic_path` / :func:`atomic_h5` / :func:`write_text_atomic`: readers never see a partial
  file; the file gets the mode the umask implies (``0o666 & ~umask``), and stale temporary files of
  the same target left by a killed writer are removed (:func:`remove_stale_temps`).
* :func:`same_path` / :func:`check_output`: an output that is one of the inputs is refused; an
  existing output is only replaced with ``force``.
* :func:`work_lock`: a lock file (owner PID inside) that keeps two runs out of one work directory.
* :func:`describe_dataset` / :data:`CONVENTIONS`: datasets that describe themselves to readers that do
  not know this code (MATLAB, Julia, h5dump): axes, SI units, column names, names of integer codes.
"""
from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

__all__ = ["atomic_path", "atomic_h5", "write_text_atomic", "plain", "json_default", "write_trajectory",
           "read_trajectory", "code_version", "remove_stale_temps", "pid_alive", "same_path", "check_output",
           "work_lock", "LOCK_NAME", "describe_dataset", "CONVENTIONS", "CONTROLLER_STATE_UNIT"]


def code_version() -> str:
    try:
        from importlib.metadata import version
        return version("hsim-certify")
    except Exception:  # not installed as a distribution
        return "0+unknown"


def pid_alive(pid: int) -> bool:
    """True if a process with this id exists (also one of another user); False for pid <= 0."""
    if int(pid) <= 0:
        return False
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # exists, owned by someone else
        return True
    except OSError as exc:
        return exc.errno != errno.ESRCH
    return True


def _umask() -> int:
    """The process umask, read without changing it where the OS exposes it (Linux /proc)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)        # no other way to read it: set and restore at once
    os.umask(old)
    return old


def remove_stale_temps(path) -> list[Path]:
    """Delete the temporary files of target ``path`` whose writer process no longer exists.

    :func:`atomic_path` names its temporary ``.<name>.<pid>.<random>.tmp`` next to the
    target (a temporary of a temporary: ``..<name>.<pid>...``); a writer killed
    before the rename (kill -9, power loss) leaves it behind. Files of a live
    writer, of this process, of other targets or with an unreadable pid are kept.
    Returns the removed paths.
    """
    path = Path(path)
    removed = []
    if not path.parent.is_dir():
        return removed
    found = list(path.parent.glob(f".{path.name}.*.tmp")) + list(path.parent.glob(f"..{path.name}.*.tmp"))
    for f in found:
        parts = f.name.lstrip(".")[len(path.name) + 1:].split(".")
        try:
            pid = int(parts[0])
        except (ValueError, IndexError):
            continue
        if pid == os.getpid() or pid_alive(pid):
            continue
        try:
            f.unlink()
            removed.append(f)
        except FileNotFoundError:
            pass
    return removed


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; on success fsync it and ``os.replace`` it onto
    ``path``, on any error (KeyboardInterrupt included) remove it. Readers never see a partial file.

    The file gets the permissions of a plainly created file (``0o666 & ~umask``; ``mkstemp``
    alone would give 0600). Stale temporary files of the same target left by killed writers
    are removed first (:func:`remove_stale_temps`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(path)
    # the writer's pid in the name lets a later run tell a killed writer's leftovers from a live one's
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextmanager
def atomic_h5(path):
    """Open a temporary HDF5 file next to ``path``; rename it onto ``path`` only on success."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as fh:
            yield fh


def write_text_atomic(path, text: str) -> None:
    """Write a text file atomically (see :func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def same_path(a, b) -> bool:
    """True if ``a`` and ``b`` name the same file: ``os.path.samefile`` where both exist (hard and
    symbolic links included), else equality of the resolved paths."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_output(out, inputs=(), *, force: bool = False, option: str = "--out") -> Path:
    """Refuse an output path that is one of ``inputs``, or an existing file without ``force``.

    Raises ``ValueError`` naming the path and the rule (the CLIs exit with code 2); returns
    ``Path(out)``. Nothing is created or changed.
    """
    out = Path(out)
    for src in inputs:
        if src is not None and same_path(out, src):
            raise ValueError(f"`{option}` {str(out)!r} is the input file {str(src)!r}; an output must not "
                             "overwrite an input: choose another path")
    if out.is_dir():
        raise ValueError(f"`{option}` {str(out)!r} is a directory; it must be a file path")
    if out.exists() and not force:
        raise ValueError(f"`{option}` {str(out)!r} already exists; use --force to overwrite it or choose "
                         "another path")
    return out


#: Name of the lock file :func:`work_lock` creates in a work directory.
LOCK_NAME = "lock"


def _read_pid(fd) -> int | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        return int(os.read(fd, 64).decode("ascii").split()[0])
    except (OSError, ValueError, IndexError, UnicodeDecodeError):
        return None


@contextmanager
def work_lock(directory):
    """Hold ``<directory>/lock`` for the duration of the block; yields the lock path.

    The lock file holds the owner's PID and is ``flock``-ed while held. It is *live*
    if the ``flock`` is held or the recorded PID is another running process; a live
    lock raises ``ValueError`` naming the owner PID and the lock file. A *stale* lock
    (its PID is dead and nobody holds the ``flock``, e.g. after kill -9) is taken
    over. The lock file is removed on exit.
    """
    import fcntl
    directory = Path(directory)
    lock = directory / LOCK_NAME
    fd = None
    for _ in range(20):
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = _read_pid(fd)
            os.close(fd)
            raise ValueError(f"{directory} is in use by process {owner if owner is not None else '?'} "
                             f"(lock file {lock}); wait until it has finished or stop it, then run again") from None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if not same:                 # the previous owner removed the file between our open and flock
            os.close(fd)
            fd = None
            continue
        owner = _read_pid(fd)
        if owner is not None and owner != os.getpid() and pid_alive(owner):
            os.close(fd)
            raise ValueError(f"{directory} is in use by process {owner} (lock file {lock}); wait until it has "
                             f"finished or stop it (if process {owner} is not an hsim run, delete {lock}), "
                             "then run again")
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        os.fsync(fd)
        break
    else:
        raise ValueError(f"could not take the lock file {lock}: it keeps being replaced")
    try:
        yield lock
    finally:
        try:
            if os.stat(lock).st_ino == os.fstat(fd).st_ino:
                os.unlink(lock)
        except FileNotFoundError:
            pass
        finally:
            os.close(fd)


def plain(x, *, finite_only: bool = False):
    """JSON-ready copy: numpy scalars and arrays -> Python, tuples -> lists, dict keys -> str;
    with ``finite_only`` non-finite floats become None (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): plain(v, finite_only=finite_only) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v, finite_only=finite_only) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist(), finite_only=finite_only)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return None if finite_only and not math.isfinite(v) else v
    return x


def json_default(o):
    """``default=`` hook for json.dumps: numpy values, paths, sets; anything else by repr."""
    if isinstance(o, (np.generic, np.ndarray)):
        return plain(o)
    if isinstance(o, (Path, os.PathLike)):
        return str(o)
    if isinstance(o, (set, frozenset)):
        return list(o)
    return repr(o)


#: Root attribute ``conventions`` of the files written here: how their datasets describe themselves.
CONVENTIONS = ("axes: JSON list naming the dimensions in HDF5 (C, row-major) order, as h5py and h5dump show "
               "them; MATLAB h5read and Julia HDF5.jl show them reversed. unit: SI unit of every value ('-': "
               "dimensionless). columns, units: JSON lists, one name and one SI unit per index of the axis "
               "columns_axis (default: the last axis). "
               "names: JSON object mapping each integer code (a decimal string) to its name. A root attribute A "
               "with a unit has a sibling A_unit (A_units for a vector or a JSON object of values, with "
               "A_columns naming a vector's entries). See docs/file-format.md (certificates) and docs/montecarlo.md "
               "(simulation results).")
#: Unit recorded for a controller state: it depends on the realization (``x_c' = A_c x_c + B_c e``).
CONTROLLER_STATE_UNIT = "controller state"


def describe_dataset(dset, axes, *, unit=None, columns=None, units=None, names=None) -> None:
    """Label an HDF5 dataset (attributes, see :data:`CONVENTIONS`); the values are not touched.

    Parameters
    ----------
    dset : h5py.Dataset
    axes : sequence of str
        One name per dimension, in HDF5 (C) order; attribute ``axes``.
    unit : str, optional
        SI unit of every value (``"-"``: dimensionless); attribute ``unit``.
    columns, units : sequence of str, optional
        Given together: the name and SI unit of each index of the last axis (a table); attributes
        ``columns`` and ``units``.
    names : mapping int -> str, optional
        The name of each integer code (an enumeration); attribute ``names``, a JSON object whose
        keys are the codes as decimal strings (``{"0": "decreasing", ...}``).

    Raises
    ------
    ValueError
        ``axes`` not one name per dimension, ``columns`` or ``units`` not one entry per index of the
        last axis, or only one of them given.
    """
    axes = [str(a) for a in axes]
    if len(axes) != dset.ndim:
        raise ValueError(f"`axes` of {dset.name} must name each of its {dset.ndim} dimensions, got {axes!r}")
    if (columns is None) != (units is None):
        raise ValueError(f"`columns` and `units` of {dset.name} must be given together")
    if columns is not None:
        for field_, v in (("columns", columns), ("units", units)):
            if dset.ndim == 0 or len(v) != dset.shape[-1]:
                raise ValueError(f"`{field_}` of {dset.name} must have one entry per index of its last axis "
                                 f"(shape {dset.shape}), got {len(v)}")
        dset.attrs["columns"] = json.dumps([str(c) for c in columns])
        dset.attrs["units"] = json.dumps([str(u) for u in units])
    dset.attrs["axes"] = json.dumps(axes)
    if unit is not None:
        dset.attrs["unit"] = str(unit)
    if names is not None:
        dset.attrs["names"] = json.dumps({str(int(k)): str(v) for k, v in names.items()})


def write_trajectory(traj, path) -> None:
    """t [s], x (time x state, SI), u [V] datasets, each labelled (:func:`describe_dataset`); state names and
    units, parameters (with ``params_units``), controller, model, x_pd [m], rtol [-], the per-state atol
    (``atol_columns``, ``atol_units``), status, stats and t_last [s] as root attributes."""
    from hsim.model.closed_loop import STATE_UNITS
    from hsim.model.params import UNITS
    names = list(traj.state_names)
    units = [STATE_UNITS.get(s, CONTROLLER_STATE_UNIT) for s in names]
    params = traj.params.to_dict()
    with atomic_h5(path) as fh:
        describe_dataset(fh.create_dataset("t", data=traj.t), ["time"], unit="s")
        describe_dataset(fh.create_dataset("x", data=traj.x), ["time", "state"], columns=names, units=units)
        describe_dataset(fh.create_dataset("u", data=traj.u), ["time"], unit="V")
        a = fh.attrs
        a["state_names"] = json.dumps(names)
        a["state_units"] = json.dumps(units)
        a["params"] = json.dumps(params)
        a["params_units"] = json.dumps({k: UNITS.get(k, "-") for k in params})
        a["controller"] = json.dumps(traj.controller.to_dict())
        a["model"] = traj.model
        a["x_pd"] = traj.x_pd
        a["x_pd_unit"] = "m"
        a["rtol"] = traj.rtol
        a["rtol_unit"] = "-"
        a["atol"] = np.asarray(traj.atol)
        a["atol_columns"] = json.dumps(names)
        a["atol_units"] = json.dumps(units)
        a["status"] = str(traj.status)           # the name (a Status member is a str)
        a["message"] = traj.message
        a["stats"] = json.dumps(traj.stats)
        a["t_last"] = traj.t_last
        a["t_last_unit"] = "s"
        a["conventions"] = CONVENTIONS
        a["version"] = code_version()


def read_trajectory(path) -> dict:
    """The datasets and decoded attributes of a file written by :func:`write_trajectory`."""
    with h5py.File(path, "r") as fh:
        out = {k: fh[k][()] for k in ("t", "x", "u")}
        for k, v in fh.attrs.items():
            if k in ("state_names", "state_units", "params", "params_units", "controller", "stats", "atol_columns",
                     "atol_units"):
                v = json.loads(v)
            out[k] = v
    return out
