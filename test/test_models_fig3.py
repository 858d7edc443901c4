"""Paper Fig. 3: FMSS after 20 min of a pitch-rate sine (0.2 rad/s), linear vs nonlinear.

The linear peak (0.18 Hz) is a calibration input (SPEC §4); the nonlinear peak (paper 0.165 Hz)
and "linear above nonlinear" are predictions, tested against the paper without any tuning.
"""
import numpy as np
import pytest

from kinetosis_ros.models import calibration
from kinetosis_ros.models.sweeps import pitch_sweep

PAPER_LINEAR_PEAK_HZ = 0.18     # paper, Fig. 3 text
PAPER_NONLINEAR_PEAK_HZ = 0.165  # paper, Fig. 3 text
OUR_NONLINEAR_PEAK_HZ = 0.180   # measured with the calibrated set: no peak shift (see README)


@pytest.fixture(scope="module")
def sweep():
    freq = np.unique(np.concatenate([np.geomspace(0.01, 3.0, 16), np.arange(0.10, 0.5001, 0.02)]))
    return pitch_sweep(freq)


def test_linear_peak_is_the_calibrated_018_hz(sweep):
    assert sweep.peak_hz_linear == pytest.approx(PAPER_LINEAR_PEAK_HZ, abs=0.005)


def test_nonlinear_peak_is_near_paper_0165_hz(sweep):
    # Issue 2's tolerance is +-0.015 Hz.  Our model puts the nonlinear peak at the linear one
    # (0.180 Hz), i.e. at the edge of that tolerance: the paper's shift is not reproduced in
    # substance; the second assertion pins our measured value so that a change shows.
    assert sweep.peak_hz_nonlinear == pytest.approx(PAPER_NONLINEAR_PEAK_HZ, abs=0.015)
    assert sweep.peak_hz_nonlinear == pytest.approx(OUR_NONLINEAR_PEAK_HZ, abs=0.003)


def test_linear_fmss_above_nonlinear_across_kinetosis_band(sweep):
    band = (sweep.freq_hz >= 0.1) & (sweep.freq_hz <= 0.5)
    assert np.all(sweep.fmss_linear[band] > sweep.fmss_nonlinear[band])


def test_nonlinear_model_rises_again_below_01_hz_outside_linearisation(sweep):
    # Below ~0.1 Hz a 0.2 rad/s rate means pitch excursions beyond 0.6 rad; the nonlinear model,
    # which rotates gravity exactly, rises again there (issue 2 asks to show it, not hide it).
    low = sweep.freq_hz < 0.1
    f_low, nl_low = sweep.freq_hz[low], sweep.fmss_nonlinear[low]
    k_min = int(np.argmin(nl_low))
    assert 0 < k_min < low.sum() - 1
    assert nl_low[0] > nl_low[k_min] * 1.05


def test_fmss_vanishes_above_the_kinetosis_band(sweep):
    high = sweep.freq_hz > 1.5
    assert sweep.fmss_linear[high].max() < 0.01 and sweep.fmss_nonlinear[high].max() < 0.01


def test_calibration_constants_are_the_papers():
    assert calibration.PAPER_FIG3_LINEAR_PEAK_HZ == PAPER_LINEAR_PEAK_HZ
    assert calibration.PAPER_FIG3_NONLINEAR_PEAK_HZ == PAPER_NONLINEAR_PEAK_HZ


def test_in1_pitch_sweep_peaks_in_the_kinetosis_band_and_leaves_the_paper_models_alone():
    # Issue 10: IN1 beside the paper's models on Fig. 3 (shorter grid and exposure here; the
    # README figure uses the full sweep).  IN1 reads the accelerometer of the same rotation.
    freq = np.array([0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.5, 1.0])
    both = pitch_sweep(freq, duration_s=600.0, dt_s=0.02, models=("linear", "nonlinear", "in1"))
    paper = pitch_sweep(freq, duration_s=600.0, dt_s=0.02)
    np.testing.assert_array_equal(both.fmss_nonlinear, paper.fmss_nonlinear)
    assert paper.msi_in1_pct is None
    assert 0.17 < both.peak_hz_in1 < 0.24
    assert both.msi_in1_pct.max() > 5.0 and both.msi_in1_pct[-1] < 0.1 * both.msi_in1_pct.max()
