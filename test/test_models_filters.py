"""The models' filters without importing scipy.signal: compiled recursions that return the same
bits as scipy's, designs that come back from the disk cache bit for bit, and a scoring run that
never imports scipy.signal once the designs are cached."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from kinetosis_ros.models import filters
from kinetosis_ros.models.iso2631 import WfWeighting
from kinetosis_ros.models.jit import numba_wanted
from kinetosis_ros.models.parameters import SVCParams
from kinetosis_ros.models.severity import lag_filter
from kinetosis_ros.models.svc_linear import axis_filters

needs_numba = pytest.mark.skipif(not numba_wanted(), reason="numba not installed/disabled: "
                                 "the recursions are scipy's own then")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("KINETOSIS_CACHE_DIR", str(tmp_path / "cache"))
    filters.clear_memory()
    yield tmp_path / "cache"
    filters.clear_memory()


@needs_numba
@pytest.mark.parametrize("shape", [(1000,), (3, 700), (2, 2, 300)])
def test_lfilter_kernel_gives_scipys_bits_and_state(shape):
    rng = np.random.default_rng(len(shape))
    b, a = lag_filter(720.0, 0.01)
    x = rng.standard_normal(shape) * 10 ** rng.uniform(-3, 3, shape)
    zi = rng.standard_normal(shape[:-1] + (2,))
    y, zf = filters.lfilter(b, a, x, zi)
    y_ref, zf_ref = signal.lfilter(b, a, x, axis=-1, zi=zi)
    assert np.array_equal(y, y_ref) and np.array_equal(zf, zf_ref)
    # continuing from the returned state equals one long call
    y2, _ = filters.lfilter(b, a, x, zf)
    y2_ref, _ = signal.lfilter(b, a, x, axis=-1, zi=zf_ref)
    assert np.array_equal(y2, y2_ref)


@needs_numba
def test_lfilter_kernel_normalises_by_a0_like_scipy():
    b, a = np.array([0.3, 0.2, 0.1]), np.array([1.7, -0.4, 0.05])
    x = np.linspace(-1, 3, 500)
    y, zf = filters.lfilter(b, a, x, np.zeros(2))
    y_ref, zf_ref = signal.lfilter(b, a, x, zi=np.zeros(2))
    assert np.array_equal(y, y_ref) and np.array_equal(zf, zf_ref)


@needs_numba
@pytest.mark.parametrize("lead", [(), (4,)])
def test_sosfilt_kernel_gives_scipys_bits_and_state(lead):
    rng = np.random.default_rng(7)
    sos = WfWeighting().sos(100.0)
    x = rng.standard_normal(lead + (2000,))
    zi = rng.standard_normal((sos.shape[0],) + lead + (2,))
    y, zf = filters.sosfilt(sos, x, zi)
    y_ref, zf_ref = signal.sosfilt(sos, x, axis=-1, zi=zi)
    assert np.array_equal(y, y_ref) and np.array_equal(zf, zf_ref)
    assert zf.shape == zf_ref.shape


def test_designs_come_back_from_disk_bit_for_bit(cache):
    params = SVCParams()
    fresh = {"lag": lag_filter(720.0, 0.01), "axes": axis_filters(params, 0.01),
             "wf": WfWeighting().sos(100.0)}
    stored = json.loads((cache / filters.CACHE_FILE).read_text())
    assert len(stored) == 3
    filters.clear_memory()   # the next calls read the file
    again = {"lag": lag_filter(720.0, 0.01), "axes": axis_filters(params, 0.01),
             "wf": WfWeighting().sos(100.0)}
    assert np.array_equal(np.concatenate(fresh["lag"]), np.concatenate(again["lag"]))
    for (b, a), (b2, a2) in zip(fresh["axes"], again["axes"]):
        assert np.array_equal(b, b2) and np.array_equal(a, a2)
    assert np.array_equal(fresh["wf"], again["wf"])
    # and they are scipy's designs
    num, den = [1.0], np.polymul([720.0, 1.0], [720.0, 1.0])
    b_ref, a_ref, _ = signal.cont2discrete((num, den), 0.01, method="foh")
    assert np.array_equal(again["lag"][0], np.ravel(b_ref))
    assert np.array_equal(again["lag"][1], np.ravel(a_ref))


def test_a_different_argument_is_a_different_design(cache):
    b1, _ = lag_filter(720.0, 0.01)
    b2, _ = lag_filter(720.0, 0.02)
    assert not np.array_equal(b1, b2)
    assert len(json.loads((cache / filters.CACHE_FILE).read_text())) == 2


def test_unwritable_or_damaged_cache_only_designs_again(cache, monkeypatch):
    cache.mkdir(parents=True)
    (cache / filters.CACHE_FILE).write_text("{not json")
    b, a = lag_filter(720.0, 0.01)
    num, den = [1.0], np.polymul([720.0, 1.0], [720.0, 1.0])
    b_ref, _, _ = signal.cont2discrete((num, den), 0.01, method="foh")
    assert np.array_equal(b, np.ravel(b_ref))
    filters.clear_memory()
    monkeypatch.setenv("KINETOSIS_CACHE_DIR", "/proc/kinetosis-not-writable")
    assert np.array_equal(lag_filter(720.0, 0.01)[0], b)


def test_score_imports_neither_scipy_signal_nor_rosbags_once_designs_are_cached(
        cache, tmp_path):
    from kinetosis_ros.io.synthetic import SineMotion, write_imu_bag

    bag = tmp_path / "bag"
    write_imu_bag(bag, 20.0, 50.0, SineMotion(pitch_amp_rad=0.05, pitch_freq_hz=0.2,
                                              heave_amp_mps2=0.5, heave_freq_hz=0.2))
    # What the command loaded, said at its exit (an atexit handler: the command ends the
    # process itself, as `python -m kinetosis_ros.cli.main` does)
    probe = ("import atexit, sys, runpy; sys.argv = ['kinetosis', 'score', sys.argv[1], '--json']\n"
             "atexit.register(lambda: print('LOADED', ' '.join(\n"
             "    m for m in ('scipy.signal', 'rosbags') if m in sys.modules)))\n"
             "runpy.run_module('kinetosis_ros.cli.main', run_name='__main__')\n")
    env = dict(os.environ, KINETOSIS_CACHE_DIR=str(cache))
    runs = [subprocess.run([sys.executable, "-c", probe, str(bag)], capture_output=True,
                           text=True, env=env, timeout=300) for _ in range(2)]
    for run in runs:
        assert run.returncode == 0, run.stderr
    first, second = (r.stdout.rsplit("LOADED", 1)[1].split() for r in runs)
    assert "scipy.signal" in first   # an empty cache: the designs were made with scipy
    assert "rosbags" not in second, second
    if numba_wanted():
        assert "scipy.signal" not in second, second
    scored = [json.loads(r.stdout.rsplit("LOADED", 1)[0]) for r in runs]
    assert scored[0]["fmss_final"] == scored[1]["fmss_final"]
    assert scored[0]["msdv_z"] == scored[1]["msdv_z"]


def test_an_edited_design_is_never_read_back_stale(cache, tmp_path, monkeypatch):
    import importlib

    module = tmp_path / "mod_design_probe.py"
    module.write_text("def compute(x):\n    return ([x, 1.0],)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    probe = importlib.import_module("mod_design_probe")
    assert filters.design("probe", probe.compute, 2.0)[0].tolist() == [2.0, 1.0]
    module.write_text("def compute(x):\n    return ([x, 30.0],)\n")   # the design code changes (and its size: no stale .pyc)
    importlib.invalidate_caches()
    probe = importlib.reload(probe)
    filters.clear_memory()
    assert filters.design("probe", probe.compute, 2.0)[0].tolist() == [2.0, 30.0]


@pytest.mark.skipif(not numba_wanted(), reason="numba not installed or KINETOSIS_NO_NUMBA set")
@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([(40, 3), (3, 17, 3), (2, 2, 9, 3)]),
       st.sampled_from([2.0, 1.5, 3.0]), st.booleans(), st.booleans())
def test_compiled_severity_equals_the_numpy_stages_bit_for_bit(seed, shape, n, continuing,
                                                                strided):
    """``severity_score`` (one compiled pass) against its numpy stages, norm3 -> Hill -> the
    lag's lfilter: the same bits, the same lag state, for batches, streams and strided views."""
    from kinetosis_ros.models import frames, severity
    from kinetosis_ros.models.parameters import SeverityParams

    rng = np.random.default_rng(seed)
    conflict = rng.normal(size=shape) * rng.choice([1e-3, 0.3, 5.0])
    if strided:
        conflict = np.repeat(conflict, 2, axis=-2)[..., ::2, :]
    params = SeverityParams(n=n)
    state = severity.LagState(rng.normal(size=shape[:-2] + (2,))) if continuing else None
    compiled, lag = severity.severity_score(conflict, 0.01, params, state)
    numpy_stages, lag_ref = severity.severity_from_norm(frames.norm3(conflict), 0.01, params,
                                                        state)
    np.testing.assert_array_equal(compiled, numpy_stages)
    np.testing.assert_array_equal(lag.zi, lag_ref.zi)
    assert compiled.shape == shape[:-1]
