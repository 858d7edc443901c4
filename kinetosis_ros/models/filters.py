"""The discrete filters the models run: designs kept exactly on disk, recursions compiled.

Three filters sit on every scoring path: the severity lag ``1/(tau_I s + 1)^2``, the linear
model's three conflict filters (both first-order hold, ``scipy.signal.cont2discrete``) and the
ISO 2631-1 W_f weighting (bilinear, second-order sections).  Importing ``scipy.signal`` to
design and run them costs ~1 s of CPU, more than reading and scoring a one-hour bag, so:

* :func:`design` computes a design once with scipy and keeps its coefficients on disk (JSON,
  whose float text round-trips every double exactly), keyed by the design's name, its
  arguments, the scipy version and a hash of the module that computes it; later runs read
  them back bit for bit, the way numba keeps its compiled kernels.  Where the cache cannot be written (read-only home) every run designs
  again; nothing else changes.
* :func:`lfilter` and :func:`sosfilt` run the recursions as compiled kernels written in the
  operation order of scipy's own C loops (direct form II transposed; cascaded sections), so
  they return the same bits as ``scipy.signal.lfilter``/``sosfilt`` (tested); without numba
  they call scipy.

Cache: one file, ``filter_designs.json``, in :func:`~kinetosis_ros.models.cache.cache_dir`;
safe to delete.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from kinetosis_ros.models.cache import cache_dir
from kinetosis_ros.models.jit import njit, numba_wanted

CACHE_FILE = "filter_designs.json"
_MEMORY = {}   # key -> tuple of arrays, this process
_DISK = None   # the cache file's entries, read once


def design(name, compute, *args):
    """``compute(*args)`` (a tuple of float arrays), from the cache when it has been computed
    before with the same scipy: the same bits either way.  ``args`` must have a stable repr
    (floats, tuples, frozen dataclasses)."""
    key = f"{name}{args!r} scipy {_scipy_version()} source {_source_tag(compute)}"
    if key in _MEMORY:
        return _MEMORY[key]
    stored = _disk_entries().get(key)
    if stored is not None:
        value = tuple(np.array(part, dtype=float) for part in stored)
    else:
        value = tuple(np.asarray(part, dtype=float) for part in compute(*args))
        _store(key, [part.tolist() for part in value])
    _MEMORY[key] = value   # shared by every caller, as an lru_cache would: do not modify
    return value


def _scipy_version():
    """scipy's version, from the name of its installed ``.dist-info`` directory, without
    importing scipy (~50 ms, more than reading a cached design); where that is not clear
    (no or several of them), scipy's own ``__version__``."""
    global _SCIPY_VERSION
    if _SCIPY_VERSION is None:
        import importlib.util

        spec = importlib.util.find_spec("scipy")
        site = Path(spec.origin).parent.parent if spec and spec.origin else None
        found = sorted(site.glob("scipy-*.dist-info")) if site is not None else []
        if len(found) == 1:
            _SCIPY_VERSION = found[0].name[len("scipy-"):-len(".dist-info")]
        else:
            import scipy

            _SCIPY_VERSION = scipy.__version__
    return _SCIPY_VERSION


_SCIPY_VERSION = None


def _source_tag(compute):
    """Hash of the source file that defines ``compute``: editing the design code (or anything
    beside it in its module) makes a new key, so a stale design is never read back."""
    import hashlib

    path = compute.__code__.co_filename
    tag = _SOURCE_TAGS.get(path)
    if tag is None:
        try:
            tag = hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]
        except OSError:
            tag = "unknown"
        _SOURCE_TAGS[path] = tag
    return tag


_SOURCE_TAGS = {}


def _disk_entries():
    global _DISK
    if _DISK is None:
        try:
            _DISK = json.loads((cache_dir() / CACHE_FILE).read_text(encoding="utf-8"))
            if not isinstance(_DISK, dict):
                _DISK = {}
        except (OSError, ValueError, TypeError):   # none yet, damaged, or no cache dir
            _DISK = {}
    return _DISK


def _store(key, value):
    """Add one entry to the cache file (atomically: concurrent writers never leave a torn
    file; one may drop the other's entry, which is then designed again)."""
    entries = _disk_entries()
    entries[key] = value
    directory = cache_dir()
    if directory is None:
        return
    import tempfile   # here: only writing the cache needs it (~6 ms of every start otherwise)

    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".filter_designs.", dir=directory)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(entries, f)
        os.replace(tmp, directory / CACHE_FILE)
    except OSError:
        pass   # not writable: designed again next time, same result


def clear_memory():
    """Forget the designs of this process (tests: force a read from disk)."""
    global _DISK
    _MEMORY.clear()
    _SOURCE_TAGS.clear()
    _DISK = None


# --------------------------------------------------------------------------------------------
# the recursions
# --------------------------------------------------------------------------------------------
@njit(cache=True, nogil=True,
      signature="void(f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1])")
def _lfilter_kernel(b, a, x, z, y):
    """Direct form II transposed over the rows of ``x`` (N, T), state ``z`` (N, order) updated
    in place; the operation order of scipy's ``lfilter`` C loop (coefficients already divided
    by ``a[0]``)."""
    order = b.shape[0] - 1
    for i in range(x.shape[0]):
        for k in range(x.shape[1]):
            xn = x[i, k]
            if order == 0:
                y[i, k] = xn * b[0]
                continue
            yn = z[i, 0] + b[0] * xn
            for n in range(order - 1):
                z[i, n] = z[i, n + 1] + xn * b[n + 1] - yn * a[n + 1]
            z[i, order - 1] = xn * b[order] - yn * a[order]
            y[i, k] = yn


@njit(cache=True, nogil=True, signature="void(f8[:, ::1], f8[:, ::1], f8[:, :, ::1])")
def _sosfilt_kernel(sos, x, zi):
    """Cascaded second-order sections over the rows of ``x`` (N, T) in place, state ``zi``
    (N, sections, 2); the operation order of scipy's ``sosfilt`` loop."""
    for i in range(x.shape[0]):
        for n in range(x.shape[1]):
            x_cur = x[i, n]
            for s in range(sos.shape[0]):
                x_new = sos[s, 0] * x_cur + zi[i, s, 0]
                zi[i, s, 0] = sos[s, 1] * x_cur - sos[s, 4] * x_new + zi[i, s, 1]
                zi[i, s, 1] = sos[s, 2] * x_cur - sos[s, 5] * x_new
                x_cur = x_new
            x[i, n] = x_cur


def lfilter(b, a, x, zi):
    """``scipy.signal.lfilter(b, a, x, axis=-1, zi=zi)`` for float ``x`` (..., T) and
    ``zi`` (..., max(len(a), len(b)) - 1): ``(y, zf)``, the same bits."""
    b, a = np.asarray(b, dtype=float), np.asarray(a, dtype=float)
    x = np.asarray(x, dtype=float)
    if not numba_wanted() or len(a) != len(b) or a[0] == 0:
        from scipy import signal

        return signal.lfilter(b, a, x, axis=-1, zi=zi)
    b, a = b / a[0], a / a[0]
    lead = x.shape[:-1]
    x2 = np.ascontiguousarray(x.reshape(-1, x.shape[-1]))
    z = np.array(np.broadcast_to(zi, lead + (len(b) - 1,)), dtype=float).reshape(-1, len(b) - 1)
    y = np.empty_like(x2)
    _lfilter_kernel(b, a, x2, z, y)
    return y.reshape(x.shape), z.reshape(lead + (len(b) - 1,))


def sosfilt(sos, x, zi):
    """``scipy.signal.sosfilt(sos, x, axis=-1, zi=zi)`` for float ``x`` (..., T) and ``zi``
    (sections, ..., 2): ``(y, zf)``, the same bits."""
    x = np.asarray(x, dtype=float)
    if not numba_wanted():
        from scipy import signal

        return signal.sosfilt(sos, x, axis=-1, zi=zi)
    sos = np.ascontiguousarray(sos, dtype=float)
    lead = x.shape[:-1]
    y = np.array(x.reshape(-1, x.shape[-1]), dtype=float, order="C")
    z = np.array(np.moveaxis(np.asarray(zi, dtype=float), 0, -2), order="C").reshape(
        -1, sos.shape[0], 2)   # a copy: the caller's zi stays as it was
    _sosfilt_kernel(sos, y, z)
    return y.reshape(x.shape), np.moveaxis(z.reshape(lead + (sos.shape[0], 2)), -2, 0)
