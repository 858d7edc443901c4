"""The compiled kernels' three paths (models/jit.py): ahead of time, numba's JIT, numpy.

The ahead-of-time module is numba's pycc output of the same functions, so the proof is
that a whole score agrees bit for bit with the JIT path and that it runs without importing
numba; and that a call whose arguments pycc would misread (it does not check them) takes the
JIT path instead.
"""
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kinetosis_ros.cli import kernels as kernels_cli
from kinetosis_ros.models import jit

ROOT = Path(__file__).resolve().parents[1]
DEMO_BAG = ROOT / "bags" / "graph_new_seed1_lockstep_60s"
KINETOSIS = [sys.executable, "-m", "kinetosis_ros.cli.main"]

needs_numba = pytest.mark.skipif(not jit.numba_installed(), reason="numba is not installed")

SCORE_AND_SAY_WHAT_WAS_IMPORTED = r"""
import contextlib, io, json, sys
from kinetosis_ros.cli.main import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    code = main(sys.argv[1:])
from kinetosis_ros.models import jit
print(json.dumps({"code": code, "result": out.getvalue(),
                  "numba_imported": "numba" in sys.modules,
                  "paths": {n: k.path for n, k in jit.aot_kernels().items()}}))
"""


def _env(**extra):
    env = {k: v for k, v in os.environ.items()
           if k not in ("KINETOSIS_NO_AOT", "KINETOSIS_NO_NUMBA")}
    env.update(extra)
    return env


def _built(env):
    run = subprocess.run(KINETOSIS + ["kernels", "--json"], env=env, capture_output=True,
                         text=True, timeout=120)
    return json.loads(run.stdout)["built"]


@pytest.fixture(scope="module")
def aot_env(tmp_path_factory):
    """An environment whose cache directory holds the ahead-of-time module for these sources:
    the user's (scripts/bootstrap.sh built it), else one built here."""
    env = _env()
    if _built(env):
        return env
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: the ahead-of-time module cannot be built here")
    if importlib.util.find_spec("numba.pycc") is None:
        pytest.skip("this numba has no pycc (deprecated by numba): kernels stay on the JIT")
    env = _env(KINETOSIS_CACHE_DIR=str(tmp_path_factory.mktemp("kinetosis_cache")))
    run = subprocess.run(KINETOSIS + ["kernels", "--build"], env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert _built(env)
    return env


@pytest.fixture
def aot_in_process(aot_env, monkeypatch):
    """This process looks for the ahead-of-time module of ``aot_env`` (and forgets it after)."""
    if "KINETOSIS_CACHE_DIR" in aot_env:
        monkeypatch.setenv("KINETOSIS_CACHE_DIR", aot_env["KINETOSIS_CACHE_DIR"])
    else:
        monkeypatch.delenv("KINETOSIS_CACHE_DIR", raising=False)
    monkeypatch.delenv("KINETOSIS_NO_AOT", raising=False)
    monkeypatch.delenv("KINETOSIS_NO_NUMBA", raising=False)
    jit.forget_loaded()
    yield
    jit.forget_loaded()


def _score(env, *args):
    run = subprocess.run([sys.executable, "-c", SCORE_AND_SAY_WHAT_WAS_IMPORTED, "score",
                          str(DEMO_BAG), "--json", *args], env=env, capture_output=True,
                         text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


@needs_numba
@pytest.mark.parametrize("model", ["both", "all"])
def test_ahead_of_time_scores_bit_for_bit_as_the_jit_and_without_numba(aot_env, model):
    aot = _score(aot_env, "--model", model)
    jit_run = _score(dict(aot_env, KINETOSIS_NO_AOT="1"), "--model", model)
    assert aot["code"] == jit_run["code"] == 0
    assert aot["result"] == jit_run["result"]           # the whole JSON document, every digit
    assert not aot["numba_imported"]
    assert jit_run["numba_imported"]
    used = {name for name, path in aot["paths"].items() if path == "aot"}
    assert set(aot["paths"].values()) <= {"aot", "not resolved yet"}
    assert "kinetosis_ros__models__svc_nonlinear___serial_kernel" in used
    assert "kinetosis_ros__io__imu_batch___imu_batch_kernel" in used
    if model == "all":
        assert "kinetosis_ros__models__svc_in1___serial_kernel" in used
    assert set(jit_run["paths"].values()) <= {"jit", "not resolved yet"}


@needs_numba
def test_arguments_pycc_would_misread_take_the_jit_path(aot_in_process, monkeypatch):
    """Non-contiguous, other dtype, read-only output: the JIT's answer (or its error), never
    the pycc function reading the wrong bytes."""
    from kinetosis_ros.models import filters

    original = filters._sosfilt_kernel   # a fresh, unresolved twin; the registry keeps this one
    monkeypatch.setitem(jit._KERNELS, original.export_name, original)
    kernel = jit.Kernel(original.py_func, {"cache": True}, original.signature)
    assert jit.aot_function(kernel) is not None
    rng = np.random.default_rng(3)
    sos = np.array([[0.2, 0.4, 0.2, 1.0, -0.5, 0.1]])
    wide = rng.normal(size=(3, 40))

    def run(x):
        zi = np.zeros((x.shape[0], 1, 2))       # (streams, sections, 2)
        y = np.array(x, dtype=np.float64, order="C")
        kernel(sos, y, zi)
        return y, kernel.path

    contiguous, path = run(wide[:, ::2].copy())
    assert path == "aot"
    zi = np.zeros((3, 1, 2))
    strided = wide[:, ::2]                       # not C-contiguous: pycc would read wide's bytes
    assert not jit.arguments_check(kernel.signature)((sos, strided, zi))
    reference = strided.copy()
    kernel.dispatcher(sos, reference, np.zeros((3, 1, 2)))
    np.testing.assert_array_equal(reference, contiguous)
    frozen = np.zeros((3, 1, 2))
    frozen.setflags(write=False)                 # an output pycc would write into
    assert not jit.arguments_check(kernel.signature)((sos, contiguous.copy(), frozen))
    with pytest.raises(Exception):               # numba refuses to write a read-only array
        kernel(sos, contiguous.copy(), frozen)
    assert not jit.arguments_check(kernel.signature)((sos.astype(np.float32), contiguous, zi))


_CODES = ("b1", "u1", "i8", "f8")


@st.composite
def _argument_against_a_spec(draw):
    ndim = draw(st.integers(0, 3))
    code = draw(st.sampled_from(_CODES if ndim else ("b1", "i8", "f8")))
    contiguous = ndim > 0 and draw(st.booleans())
    readonly = ndim > 0 and draw(st.booleans())
    axes = [":"] * (ndim - 1) + ["::1" if contiguous else ":"]
    spec = code if ndim == 0 else f"{code}[{', '.join(axes)}]"
    # The value: mostly right, sometimes wrong in exactly one property.
    value_code = draw(st.sampled_from(_CODES)) if draw(st.booleans()) else code
    value_ndim = draw(st.integers(0, 3)) if draw(st.booleans()) else ndim
    if value_ndim == 0:
        value = {"b1": True, "u1": 3, "i8": 3, "f8": 2.5}[value_code]
        ok = ndim == 0 and (value_code == code or (code == "i8" and value_code == "u1"))
        return spec, value, ok, readonly
    shape = tuple(draw(st.integers(1, 4)) for _ in range(value_ndim))
    array = np.zeros(tuple(2 * s for s in shape), dtype=jit._ARRAYS[value_code])
    strided = draw(st.booleans())
    value = array[tuple(slice(None, None, 2) for _ in shape)] if strided else \
        np.zeros(shape, dtype=jit._ARRAYS[value_code])
    writable = draw(st.booleans())
    value.setflags(write=writable)
    is_contiguous = value.flags.c_contiguous
    ok = (ndim == value_ndim and value_code == code and (is_contiguous or not contiguous)
          and (writable or readonly))
    return spec, value, ok, readonly


@given(st.lists(_argument_against_a_spec(), min_size=1, max_size=5))
@settings(max_examples=300, deadline=None)
def test_arguments_check_accepts_exactly_the_signature(arguments):
    signature = f"void({', '.join(spec for spec, _, _, _ in arguments)})"
    readonly = tuple(i for i, (_, _, _, ro) in enumerate(arguments) if ro)
    accepts = jit.arguments_check(signature, readonly)
    values = tuple(value for _, value, _, _ in arguments)
    assert accepts(values) == all(ok for _, _, ok, _ in arguments)
    assert not accepts(values[:-1])              # one argument short


def test_signature_parser_reads_tuples_and_refuses_what_it_cannot_check():
    head, args = jit.parse_signature("UniTuple(i8, 3)(u1[::1], i8, b1, f8[:, :, ::1], f8[:])")
    assert head == "UniTuple(i8, 3)"
    assert args == [("u1", 1, True), ("i8", 0, False), ("b1", 0, False), ("f8", 3, True),
                    ("f8", 1, False)]
    for bad in ("void(f4[::1])", "void(f8[::1, :])", "void(c16)", "void(f8[::1]", "f8"):
        with pytest.raises(ValueError):
            jit.parse_signature(bad)


def test_the_module_is_keyed_by_the_sources_and_a_stale_one_is_never_used(tmp_path, monkeypatch):
    for folder in jit._SOURCE_DIRS:
        shutil.copytree(jit._PACKAGE / folder, tmp_path / folder,
                        ignore=shutil.ignore_patterns("__pycache__"))
    real = jit.source_key()
    with monkeypatch.context() as patch:
        patch.setattr(jit, "_PACKAGE", tmp_path)
        jit.source_key.cache_clear()
        try:
            assert jit.source_key() == real          # the same sources, the same key
            path = tmp_path / "io" / "resample.py"
            path.write_text(path.read_text() + "\n# one more line\n")
            jit.source_key.cache_clear()
            assert jit.source_key() != real
        finally:
            jit.source_key.cache_clear()
    # A module built for another signature is not used for this one.
    kernel = jit.aot_kernels()["kinetosis_ros__io__resample___interp_columns"] \
        if "kinetosis_ros__io__resample___interp_columns" in jit.aot_kernels() else None
    if kernel is None:
        import kinetosis_ros.io.resample  # noqa: F401 - registers it
        kernel = jit.aot_kernels()["kinetosis_ros__io__resample___interp_columns"]

    class Module:
        kinetosis_ros__io__resample___interp_columns = staticmethod(lambda *a: None)

    monkeypatch.setattr(jit, "_load_aot", lambda: (Module, {"kernels": {
        kernel.export_name: "void(f8[::1], f8[:, ::1], f8[::1], f8[:, ::1], i8, i4)"}}))
    assert jit.aot_function(kernel) is None
    monkeypatch.setattr(jit, "_load_aot", lambda: (Module, {"kernels": {
        kernel.export_name: kernel.signature}}))
    assert jit.aot_function(kernel) is Module.kinetosis_ros__io__resample___interp_columns


def test_every_module_with_an_ahead_of_time_kernel_is_built():
    """KERNEL_MODULES names every module that declares a signature (else `kinetosis kernels
    --build` would leave it out and it would stay on the JIT)."""
    declaring = set()
    for folder in jit._SOURCE_DIRS:
        for path in (jit._PACKAGE / folder).glob("*.py"):
            if path.name != "jit.py" and re.search(r"njit\(cache=[^\n]*signature=",
                                                   path.read_text()):
                declaring.add(f"kinetosis_ros.{folder}.{path.stem}")
    assert declaring == set(kernels_cli.KERNEL_MODULES)
    registered = kernels_cli.kernel_modules()
    assert {k.py_func.__module__ for k in registered.values()} == declaring


@needs_numba
def test_kernels_command_says_the_state_as_typed_json(aot_env, tmp_path):
    built = subprocess.run(KINETOSIS + ["kernels", "--json"], env=aot_env, capture_output=True,
                           text=True, timeout=120)
    assert built.returncode == 0, built.stderr
    doc = json.loads(built.stdout)
    assert doc["built"] is True and doc["numba_installed"] is True
    assert isinstance(doc["directory"], str) and doc["source_key"] in doc["directory"]
    assert set(doc["kernels"]) == set(kernels_cli.kernel_modules())
    assert all(isinstance(v, str) and v.endswith(")") for v in doc["kernels"].values())
    empty = subprocess.run(KINETOSIS + ["kernels", "--json"],
                           env=_env(KINETOSIS_CACHE_DIR=str(tmp_path)), capture_output=True,
                           text=True, timeout=120)
    assert empty.returncode == kernels_cli.NOT_BUILT
    assert json.loads(empty.stdout)["built"] is False


@given(n=st.integers(0, 50), min_per_thread=st.integers(1, 20))
@settings(max_examples=100, deadline=None)
def test_batch_in_threads_runs_every_index_exactly_once(n, min_per_thread):
    seen = np.zeros(n, int)

    def run(lo, hi):
        seen[lo:hi] += 1

    jit.batch_in_threads(run, n, min_per_thread)
    assert (seen == 1).all()


@needs_numba
@pytest.mark.parametrize("model", ["nonlinear", "in1"])
def test_a_batch_on_threads_equals_numbas_parallel_kernel(aot_in_process, monkeypatch, model):
    """A cabin's seats: the serial ahead-of-time kernel on one thread per core gives every
    stream the bits of numba's parallel=True kernel (which it replaces when built)."""
    from kinetosis_ros.models import svc_in1, svc_nonlinear

    module = svc_nonlinear if model == "nonlinear" else svc_in1
    serial = module._serial_kernel
    monkeypatch.setitem(jit._KERNELS, serial.export_name, serial)
    fresh = jit.Kernel(serial.py_func, serial.options, serial.signature)   # unresolved twin
    monkeypatch.setattr(module, "_serial_kernel", fresh)
    rng = np.random.default_rng(11)
    u = np.ascontiguousarray(rng.normal(size=(5, 6000, 9 if model == "nonlinear" else 6)) * 0.3)
    if model == "nonlinear":
        params = svc_nonlinear.NonlinearSVC().params
        x0 = np.zeros((5, 21))
        threaded, x_threaded = module._integrate_numba(u, 0.01, 2, x0, params)
        conflict = np.empty(u.shape[:2] + (3,))
        x_ref = x0.copy()
        module._parallel_kernel.dispatcher(u, 0.01, 2, x_ref, params.as_kernel_array(),
                                           conflict)
    else:
        model_ = svc_in1.IN1SVC()
        params, method = model_.params, 0
        x0 = np.zeros((5, 21))
        threaded, x_threaded = module._integrate_numba(u, 0.01, 2, x0, params, method)
        conflict = np.empty(u.shape[:2] + (3,))
        x_ref = x0.copy()
        module._parallel_kernel.dispatcher(u, 0.01, 2, x_ref, params.as_kernel_array(),
                                           method, conflict)
    assert fresh.path == "aot"
    np.testing.assert_array_equal(threaded, conflict)
    np.testing.assert_array_equal(x_threaded, x_ref)
