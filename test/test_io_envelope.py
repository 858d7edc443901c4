"""The envelope's compiled bin extremes (io/envelope.py) against their numpy twin: the same
picks (first extreme of a bin; a NaN first of all, as argmin/argmax) and the same bits, on
generated series with ties, signed zeros and NaN."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from kinetosis_ros.io import envelope
from kinetosis_ros.models.jit import numba_wanted

pytestmark = pytest.mark.skipif(not numba_wanted(),
                                reason="numba not installed or KINETOSIS_NO_NUMBA set")
SPECIAL = [0.0, -0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 1e300]


@st.composite
def series(draw):
    width = draw(st.integers(2, 9))
    n = width * draw(st.integers(1, 12)) + draw(st.integers(0, width - 1))   # >= one bin
    columns = draw(st.integers(1, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    v = rng.choice([-2.0, -1.0, 0.0, 1.0, 2.0], (n, columns)) if draw(st.booleans()) \
        else rng.normal(size=(n, columns))
    hit = rng.random(v.shape) < draw(st.sampled_from([0.0, 0.05, 0.3]))
    v[hit] = rng.choice(SPECIAL, int(hit.sum()))
    t = np.cumsum(rng.random(n)) + 100.0
    return t, v, width


@given(series())
@settings(max_examples=300, deadline=None)
def test_compiled_bin_extremes_equal_numpy(case):
    t, v, width = case
    got = envelope._bin_extremes(t, v, width)
    ref = envelope._bin_extremes_numpy(t, v, width)
    assert got.shape == ref.shape
    np.testing.assert_array_equal(got, ref)
    assert np.array_equal(np.signbit(got), np.signbit(ref))     # -0.0 stays -0.0


def test_a_streamed_envelope_is_the_same_with_and_without_the_kernel(monkeypatch):
    rng = np.random.default_rng(7)
    t = np.arange(200_000) * 0.01
    v = np.cumsum(rng.normal(size=(t.size, 3)), axis=0)

    def build():
        builder = envelope.EnvelopeBuilder(max_bins=300)
        for lo in range(0, t.size, 5_000):
            builder.push(t[lo:lo + 5_000], v[lo:lo + 5_000])
        return builder.result()

    compiled = build()
    monkeypatch.setattr(envelope, "numba_wanted", lambda: False)
    plain = build()
    np.testing.assert_array_equal(compiled.t_s, plain.t_s)
    np.testing.assert_array_equal(compiled.values, plain.values)
    assert compiled.samples == plain.samples == t.size
