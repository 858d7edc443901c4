"""Compiled kernels: built ahead of time when they can be, numba's JIT otherwise, the one place
that imports numba.

The models' sequential recursions (RK4 of the nonlinear model, the linear filters, the
frame conversion, the batch decoding of a bag's messages) are written once, as plain Python
functions decorated with :func:`njit`.  A call takes, in this order:

1. **The ahead-of-time module** (``kinetosis kernels --build``, which ``scripts/bootstrap.sh``
   runs): kernels that declare a ``signature`` are compiled by numba's ``pycc`` into one
   extension module in the cache directory, keyed by the sources of ``models/`` and ``io/``
   (any edit there makes it stale, and stale is never used), the Python ABI and numpy's
   version.  Loading it costs about a millisecond and no numba import; importing numba and
   loading its on-disk cache cost about 1.5 s per process, more than scoring a one-hour bag.
   A call whose arguments are not exactly the declared types (dtype, dimensions, contiguity,
   writability) takes the JIT path instead, because a pycc function does not check them.
2. **numba's JIT** (``cache=True``): compiled on the first call of a process, or loaded from
   numba's on-disk cache.  numba is imported only then.
3. **No numba** (not installed, or ``KINETOSIS_NO_NUMBA=1``): :func:`numba_wanted` is false and
   the callers take their numpy paths, tested equal to the compiled ones.

``KINETOSIS_NO_AOT=1`` skips step 1, to test the JIT path (and the ahead-of-time module
against it: same source, same bits).  The kernels referenced from other kernels are seen by
numba as their dispatchers, and :data:`prange` as ``numba.prange``, so numba compiles exactly
what it would for functions decorated with ``numba.njit``.
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import json
import os
import platform
import re
import sys
import types
from pathlib import Path

import numpy as np

from kinetosis_ros.models.cache import cache_dir

AOT_MODULE = "_kinetosis_kernels"
"""Name of the ahead-of-time extension module (one per source state, in its own directory)."""
MANIFEST = "manifest.json"

_KERNELS = {}   # export name -> Kernel, in definition order


@functools.lru_cache(maxsize=None)
def numba_installed():
    """True when numba can be imported (found without importing it: that takes ~0.5 s)."""
    return importlib.util.find_spec("numba") is not None


def numba_wanted():
    """True when numba is installed and not switched off by ``KINETOSIS_NO_NUMBA``: the
    callers then take their compiled paths (ahead of time or JIT)."""
    return numba_installed() and os.environ.get("KINETOSIS_NO_NUMBA", "") in ("", "0")


def aot_wanted():
    """True when the ahead-of-time module may be used (``KINETOSIS_NO_AOT`` unset)."""
    return numba_wanted() and os.environ.get("KINETOSIS_NO_AOT", "") in ("", "0")


def numba_module():
    """numba itself, imported on first use (ImportError without it)."""
    import numba
    return numba


class _Prange:
    """``numba.prange`` inside a kernel that numba compiles; ``range`` when the kernel runs as
    plain Python (the numpy paths)."""

    def __call__(self, *args):
        return range(*args)


prange = _Prange()


def njit(*, signature=None, readonly=(), **options):
    """Decorator: the function as a :class:`Kernel` (``options`` go to ``numba.njit``).

    ``signature`` (numba's string form, e.g. ``"void(f8[:, ::1], i8)"``) puts the kernel into
    the ahead-of-time module with exactly that signature; ``readonly`` lists the indices of
    array arguments it only reads (so read-only buffers, e.g. a bag's bytes, are accepted).
    """
    def decorate(py_func):
        return Kernel(py_func, options, signature, tuple(readonly))
    return decorate


class Kernel:
    """A compiled kernel: call it like the function.  ``py_func`` is the Python function;
    :attr:`dispatcher` its numba JIT dispatcher (numba imported on first use)."""

    def __init__(self, py_func, options, signature=None, readonly=()):
        functools.update_wrapper(self, py_func)
        self.py_func = py_func
        self.options = dict(options)
        self.signature = signature
        self.readonly = readonly
        self.export_name = f"{py_func.__module__}.{py_func.__qualname__}".replace(".", "__")
        self._dispatcher = None
        self._call = self._first_call
        self._path = "not resolved yet"
        if signature is not None:
            if options.get("parallel"):
                raise ValueError(f"{self.export_name}: pycc cannot compile parallel kernels")
            _KERNELS[self.export_name] = self

    def __call__(self, *args):
        return self._call(*args)

    def __repr__(self):
        return f"<Kernel {self.py_func.__module__}.{self.py_func.__qualname__}>"

    @property
    def dispatcher(self):
        """The numba JIT dispatcher (created, not compiled, on first use)."""
        if self._dispatcher is None:
            self._dispatcher = numba_module().njit(**self.options)(self.numba_function())
        return self._dispatcher

    @property
    def path(self):
        """Which implementation calls take: "aot", "jit", "python" (no numba) or "not resolved
        yet"."""
        return self._path

    def numba_function(self):
        """``py_func`` with the globals numba must see: the kernels it calls as their
        dispatchers, :data:`prange` as ``numba.prange`` (a copy; the module is not touched)."""
        code = self.py_func.__code__
        globals_ = dict(self.py_func.__globals__)
        for name in code.co_names:
            value = globals_.get(name)
            if isinstance(value, Kernel):
                globals_[name] = value.dispatcher
            elif value is prange:
                globals_[name] = numba_module().prange
        function = types.FunctionType(code, globals_, self.py_func.__name__,
                                      self.py_func.__defaults__, self.py_func.__closure__)
        function.__qualname__ = self.py_func.__qualname__
        function.__doc__ = self.py_func.__doc__
        return function

    def ahead_of_time(self):
        """True when calls take the ahead-of-time function (resolves the kernel now)."""
        if self._path == "not resolved yet":
            self._call = self._resolve()
        return self._path == "aot"

    def _first_call(self, *args):
        self._call = self._resolve()
        return self._call(*args)

    def _resolve(self):
        if not numba_installed():   # the function itself (callers prefer their numpy paths)
            self._path = "python"
            return self.py_func
        compiled = aot_function(self)
        if compiled is None:
            self._path = "jit"
            return self.dispatcher
        self._path = "aot"
        accepts = arguments_check(self.signature, self.readonly)

        def call(*args):
            if accepts(args):
                return compiled(*args)
            return self.dispatcher(*args)
        return call


def batch_in_threads(run, n, min_per_thread=1):
    """``run(lo, hi)`` over ``0..n`` split into one contiguous slice per core, in threads.

    For a serial ahead-of-time kernel over a batch of independent streams: it releases the GIL,
    so the slices run on all cores without importing numba for its ``parallel=True`` twin, and
    every stream gets exactly the serial kernel's bits."""
    workers = max(1, min(os.cpu_count() or 1, n // max(1, min_per_thread)))
    if workers == 1:
        run(0, n)
        return
    from concurrent.futures import ThreadPoolExecutor

    bounds = np.linspace(0, n, workers + 1).round().astype(int).tolist()
    with ThreadPoolExecutor(workers, thread_name_prefix="kinetosis-batch") as pool:
        for done in [pool.submit(run, lo, hi) for lo, hi in zip(bounds[:-1], bounds[1:])]:
            done.result()   # re-raises a slice's error here


def run_streams(serial, parallel, call, n, worth_all_cores):
    """Run a batch of ``n`` independent streams: ``call(kernel, lo, hi)`` runs ``kernel`` on
    streams ``lo:hi``.  On one core when ``worth_all_cores`` is false; else on every core: the
    serial ahead-of-time kernel in threads (:func:`batch_in_threads`) when it is built, numba's
    ``parallel`` twin otherwise.  Every stream gets the same bits either way."""
    if not worth_all_cores:
        call(serial, 0, n)
    elif serial.ahead_of_time():
        batch_in_threads(lambda lo, hi: call(serial, lo, hi), n)
    else:
        call(parallel, 0, n)


def aot_kernels():
    """Every kernel (imported so far) that declares an ahead-of-time signature."""
    return dict(_KERNELS)


# ---------------------------------------------------------------------------------------------
# The arguments a pycc function takes unchecked
# ---------------------------------------------------------------------------------------------

_SCALARS = {"b1": (bool, np.bool_), "i8": (int, np.integer), "i4": (int, np.integer),
            "f8": (float, np.floating)}
_ARRAYS = {"b1": np.dtype(np.bool_), "u1": np.dtype(np.uint8), "i4": np.dtype(np.int32),
           "i8": np.dtype(np.int64), "f8": np.dtype(np.float64)}
_ARG = re.compile(r"^(b1|u1|i4|i8|f8)(?:\[([:, 1]*)\])?$")


def parse_signature(signature):
    """``(return_type_text, [(code, ndim, c_contiguous) ...])`` of a numba signature string
    in the subset the kernels use: scalars ``b1 i4 i8 f8``, arrays of ``b1 u1 i4 i8 f8`` with
    ``:`` dimensions, the last optionally ``::1`` (C order)."""
    text = signature.strip()
    depth, open_at = 0, None
    for index in range(len(text) - 1, -1, -1):   # the last top-level (...) holds the arguments
        depth += (text[index] == ")") - (text[index] == "(")
        if depth == 0:
            open_at = index
            break
    if not text.endswith(")") or not open_at:
        raise ValueError(f"not a signature: {signature!r}")
    head, body = text[:open_at], text[open_at + 1:-1]
    args, depth, current = [], 0, ""
    for char in body:
        depth += char == "[" or -(char == "]")
        if char == "," and depth == 0:
            args.append(current.strip())
            current = ""
        else:
            current += char
    if current.strip():
        args.append(current.strip())
    parsed = []
    for text in args:
        match = _ARG.match(text.replace(" ", ""))
        if match is None:
            raise ValueError(f"argument type {text!r} of {signature!r} is not supported")
        code, dims = match.groups()
        if dims is None:
            if code not in _SCALARS:
                raise ValueError(f"scalar type {code!r} of {signature!r} is not supported")
            parsed.append((code, 0, False))
            continue
        axes = dims.split(",")
        if any(a not in (":", "::1") for a in axes) or "::1" in axes[:-1]:
            raise ValueError(f"array layout {text!r} of {signature!r} is not supported")
        parsed.append((code, len(axes), axes[-1] == "::1"))
    return head.strip(), parsed


def arguments_check(signature, readonly=()):
    """A predicate ``accepts(args)``: True when every argument is exactly of the signature's
    types (arrays: ndarray, dtype, ndim, aligned, C-contiguous where declared, writable unless
    listed in ``readonly``; scalars: the Python or numpy kind)."""
    _, parsed = parse_signature(signature)
    specs = []
    for index, (code, ndim, contiguous) in enumerate(parsed):
        if ndim == 0:
            specs.append((None, _SCALARS[code], 0, False, False))
        else:
            specs.append((_ARRAYS[code], None, ndim, contiguous, index not in readonly))
    count = len(specs)

    def accepts(args):
        if len(args) != count:
            return False
        for value, (dtype, kinds, ndim, contiguous, writable) in zip(args, specs):
            if dtype is None:
                if not isinstance(value, kinds) or (kinds[0] is not bool
                                                    and isinstance(value, (bool, np.bool_))):
                    return False
                continue
            if type(value) is not np.ndarray or value.dtype != dtype or value.ndim != ndim:
                return False
            flags = value.flags
            if not flags.aligned or (contiguous and not flags.c_contiguous) \
                    or (writable and not flags.writeable):
                return False
        return True
    return accepts


# ---------------------------------------------------------------------------------------------
# The ahead-of-time module: where it lives, loading it, building it
# ---------------------------------------------------------------------------------------------

_PACKAGE = Path(__file__).resolve().parent.parent
_SOURCE_DIRS = ("models", "io")


@functools.lru_cache(maxsize=None)
def source_key():
    """Hash of every source file under ``models/`` and ``io/`` (what the kernels, the helpers
    they call and the constants they fold in come from), with the Python ABI, the machine and
    numpy's version: the ahead-of-time module is used only for exactly these."""
    digest = hashlib.sha256()
    for folder in _SOURCE_DIRS:
        for path in sorted((_PACKAGE / folder).glob("*.py")):
            digest.update(f"{folder}/{path.name}\0".encode())
            digest.update(path.read_bytes())
    numpy_version = ".".join(np.__version__.split(".")[:2])
    return (f"{sys.implementation.cache_tag}-{platform.machine()}-numpy{numpy_version}-"
            f"{digest.hexdigest()[:16]}")


def aot_directory():
    """The directory of the ahead-of-time module for the current sources (None: no cache)."""
    base = cache_dir()
    return None if base is None else base / "kernels" / source_key()


_UNSET = object()
_LOADED = _UNSET


def aot_manifest():
    """The manifest of the loaded ahead-of-time module (``{"kernels": {export name:
    signature}, ...}``), or None when there is none for the current sources."""
    loaded = _load_aot()
    return None if loaded is None else loaded[1]


def forget_loaded():
    """Look for the ahead-of-time module again at the next call (after building it); kernels
    already resolved keep their implementation."""
    global _LOADED
    _LOADED = _UNSET


def _load_aot():
    global _LOADED
    if _LOADED is _UNSET:
        _LOADED = _import_aot() if aot_wanted() else None
    return _LOADED


def _import_aot():
    directory = aot_directory()
    if directory is None:
        return None
    try:
        manifest = json.loads((directory / MANIFEST).read_text(encoding="utf-8"))
        spec = importlib.util.spec_from_file_location(AOT_MODULE,
                                                      directory / manifest["library"])
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    except (OSError, ValueError, KeyError, TypeError, ImportError):   # none, or damaged
        return None
    return module, manifest


def aot_function(kernel):
    """The ahead-of-time function of ``kernel``, or None (no module, not in it, or built
    with another signature)."""
    if kernel.signature is None:
        return None
    loaded = _load_aot()
    if loaded is None:
        return None
    module, manifest = loaded
    if manifest.get("kernels", {}).get(kernel.export_name) != kernel.signature:
        return None
    return getattr(module, kernel.export_name, None)


def build_aot(kernels=None, directory=None, progress=None):
    """Compile ``kernels`` (default: :func:`aot_kernels`) into the ahead-of-time module in
    ``directory`` (default: :func:`aot_directory`), atomically: a directory is complete or
    absent.  Returns the directory.  Needs numba and a C compiler; takes about a minute."""
    import shutil
    import tempfile

    from numba.core import sigutils
    from numba.pycc import CC

    kernels = aot_kernels() if kernels is None else kernels
    directory = Path(directory) if directory is not None else aot_directory()
    if directory is None:
        raise OSError("no cache directory (set KINETOSIS_CACHE_DIR)")
    directory.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
    try:
        compiler = CC(AOT_MODULE)
        compiler.output_dir = str(work)
        compiler.verbose = False
        for name, kernel in kernels.items():
            if progress:
                progress(f"kernel {name}")
            args, return_type = sigutils.normalize_signature(kernel.signature)
            args = tuple(a.copy(readonly=True) if i in kernel.readonly else a
                         for i, a in enumerate(args))
            compiler.export(name, return_type(*args))(kernel.numba_function())
        if progress:
            progress("compiling and linking (pycc)")
        with _releasing_the_gil():
            compiler.compile()
        (library,) = [p.name for p in work.iterdir() if p.name.startswith(AOT_MODULE)]
        import numba
        manifest = {"library": library, "source_key": source_key(), "releases_gil": True,
                    "numba": numba.__version__, "numpy": np.__version__,
                    "kernels": {name: k.signature for name, k in kernels.items()}}
        (work / MANIFEST).write_text(json.dumps(manifest, indent=1), encoding="utf-8")
        try:
            work.rename(directory)
        except OSError:   # built meanwhile by another process: theirs is the same
            if not (directory / MANIFEST).exists():
                raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return directory


@contextlib.contextmanager
def _releasing_the_gil():
    """pycc's functions release the GIL while they run, as ``nogil=True`` does for the JIT:
    a reading thread and the models then use both cores.  (The kernels touch no Python
    object; pycc has no option for it, so its compile flags are patched for the build.)"""
    from numba.pycc import compiler as pycc_compiler

    original = pycc_compiler.Flags

    class ReleaseGilFlags(original):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    pycc_compiler.Flags = ReleaseGilFlags
    try:
        yield
    finally:
        pycc_compiler.Flags = original
