"""The streaming resampler: its compiled pass against its numpy path (np.interp per column),
bit for bit, and both against the analytic result of interpolating a linear signal."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kinetosis_ros.io import resample
from kinetosis_ros.io.resample import UniformResampler
from kinetosis_ros.models.jit import numba_wanted

DT_NS = 10_000_000


def _stream(seed, n, jitter_ns, gaps):
    rng = np.random.default_rng(seed)
    step = DT_NS + rng.integers(-jitter_ns, jitter_ns + 1, n)
    step[rng.integers(0, n, gaps)] *= 7                 # dropped messages: longer intervals
    t = 1_700_000_000_000_000_000 + np.cumsum(np.maximum(step, 1))
    q = rng.normal(size=(n, 4)) * 0.01 + [0.1, 0.2, 0.3, 0.9]
    q[n // 2:] *= -1                                     # a sign flip: the continuity fix
    q[rng.random(n) < 0.05] *= -1                        # and single samples flipped
    values = np.column_stack([q, rng.normal(size=(n, 6))])
    return t, values


def _resample(t, values, cuts, compiled, monkeypatch):
    monkeypatch.setattr(resample, "numba_wanted", lambda: compiled)
    r = UniformResampler(int(t[0]) + 3_000_000, DT_NS, slice(0, 4))
    parts = [r.push(t[a:b], values[a:b]) for a, b in zip([0, *cuts], [*cuts, len(t)])]
    return [np.concatenate(p) for p in zip(*parts)]


@pytest.mark.skipif(not numba_wanted(), reason="numba not installed or KINETOSIS_NO_NUMBA set")
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 3000),
       jitter_ns=st.sampled_from([0, 1, 2_000_000, 9_000_000]), gaps=st.integers(0, 5),
       n_cuts=st.integers(0, 6))
def test_compiled_resampler_equals_the_numpy_path_bit_for_bit(seed, n, jitter_ns, gaps, n_cuts):
    t, values = _stream(seed, n, jitter_ns, gaps)
    cuts = sorted(set(np.random.default_rng(seed + 1).integers(1, n, n_cuts).tolist()))
    with pytest.MonkeyPatch.context() as mp:
        compiled = _resample(t, values, cuts, True, mp)
        numpy_path = _resample(t, values, cuts, False, mp)
    for got, ref in zip(compiled, numpy_path):
        np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("compiled", [True, False] if numba_wanted() else [False])
def test_a_linear_signal_is_interpolated_exactly(compiled, monkeypatch):
    """Values linear in time come out linear on the grid, whatever the jitter and chunking;
    grid points outside the sampled interval are never produced."""
    t, _ = _stream(3, 2000, 4_000_000, 3)
    rel = (t - t[0]) * 1e-9
    values = np.column_stack([np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1)), 2.0 * rel - 1.0,
                              -0.5 * rel])
    k, grid_t, out = _resample(t, values, [500, 501, 1700], compiled, monkeypatch)
    assert grid_t[0] >= t[0] and grid_t[-1] <= t[-1]
    np.testing.assert_array_equal(np.diff(k), 1)
    g = (grid_t - t[0]) * 1e-9
    np.testing.assert_allclose(out[:, 4], 2.0 * g - 1.0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out[:, 5], -0.5 * g, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out[:, :4], [[0.0, 0.0, 0.0, 1.0]] * len(k), atol=1e-15)
