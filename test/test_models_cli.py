"""The model commands of ``kinetosis`` as a user runs them (subprocesses, JSON on stdout)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from kinetosis_ros.cli.main import build_parser


def run(*args, check=True):
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", *args],
                          capture_output=True, text=True, timeout=300)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def subparsers():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices


def subcommands():
    return sorted(subparsers())


def test_top_level_help_lists_every_command():
    out = run("--help").stdout  # end to end, as a user types it
    for command in subcommands():
        assert command in out


@pytest.mark.parametrize("command", subcommands())
def test_every_subcommand_has_help(command):
    # In-process: the same argparse objects `kinetosis COMMAND --help` prints.
    text = subparsers()[command].format_help()
    assert text.startswith("usage: kinetosis " + command) and "--help" in text


def test_linearize_json_has_table1_peaks_and_matrices(tmp_path):
    png = tmp_path / "bode.png"
    doc = json.loads(run("linearize", "--json", "--plot", str(png)).stdout)
    assert doc["peak_rad_s"]["roll"] == pytest.approx(1.0, rel=0.01)
    assert doc["peak_rad_s"]["pitch"] == pytest.approx(1.58, rel=0.01)
    assert np.shape(doc["A"]) == (21, 21) and np.shape(doc["B"]) == (21, 9)
    assert doc["jacobian_vs_analytic_max_abs_diff"] < 1e-8
    assert doc["params"]["K_vc"] == 5.0
    assert png.stat().st_size > 10000


def test_pitch_sweep_json_on_a_short_grid(tmp_path):
    png = tmp_path / "fig3.png"
    doc = json.loads(run("pitch-sweep", "--json", "--fmin", "0.1", "--fmax", "0.4", "--points", "4",
                         "--duration", "300", "--dt", "0.02", "--plot", str(png)).stdout)
    assert len(doc["freq_hz"]) == len(doc["fmss_linear"]) == len(doc["fmss_nonlinear"])
    assert 0.1 <= doc["peak_hz_linear"] <= 0.4
    assert png.stat().st_size > 10000


def write_csv(path, t, a, header="t,az"):
    with open(path, "w") as f:
        f.write(header + "\n")
        for ti, ai in zip(t, a):
            f.write(f"{ti:.6f},{ai:.6f}\n")


def test_msdv_of_a_sine_csv(tmp_path):
    t = np.arange(0, 600.0001, 0.05)
    write_csv(tmp_path / "s.csv", t, np.sin(2 * np.pi * 0.2 * t))
    doc = json.loads(run("msdv", str(tmp_path / "s.csv"), "--json").stdout)
    assert doc["msdv_z"] == pytest.approx(np.sqrt(0.5) * 0.992 * np.sqrt(600), rel=0.01)
    assert doc["vi_pct"] == pytest.approx(doc["msdv_z"] / 3)
    assert doc["resampled"] is False


def test_msdv_resamples_jittery_stamps_and_says_so(tmp_path):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.04, 0.06, 12000))
    write_csv(tmp_path / "j.csv", t, np.sin(2 * np.pi * 0.2 * t))
    proc = run("msdv", str(tmp_path / "j.csv"), "--json")
    doc = json.loads(proc.stdout)
    assert doc["resampled"] is True and "resampled" in proc.stderr
    assert doc["msdv_z"] == pytest.approx(np.sqrt(0.5) * 0.992 * np.sqrt(t[-1] - t[0]), rel=0.02)


@pytest.mark.parametrize("case,message", [
    ("backwards", "time goes backwards"),
    ("repeated", "repeated stamp"),
    ("jump", "time jump"),
    ("nan", "NaN"),
    ("column", "no column"),
])
def test_bad_csv_exits_2_with_the_reason(tmp_path, case, message):
    t = np.arange(0, 100, 0.1)
    a = np.sin(t)
    header = "t,az"
    if case == "backwards":
        t[50] = t[48]
        t[49] = t[51] + 0.01
    elif case == "repeated":
        t[50] = t[49]
    elif case == "jump":
        t[500:] += 60.0
    elif case == "nan":
        a[10] = np.nan
    elif case == "column":
        header = "time,accel"
    path = tmp_path / "bad.csv"
    write_csv(path, t, a, header)
    args = ["msdv", str(path), "--json"] + (["--column", "az", "--time-column", "time"] if case == "column" else [])
    proc = run(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr and proc.stdout == ""


def test_bos_bles_csv(tmp_path):
    t = np.arange(0, 1200.0001, 0.05)
    write_csv(tmp_path / "v.csv", t, 1.0 * np.sin(2 * np.pi * 0.16 * t))
    doc = json.loads(run("bos-bles", str(tmp_path / "v.csv"), "--json").stdout)
    assert 0 < doc["msi_pct_final"] <= doc["msi_pct_max"] <= 80
    assert doc["msi_pct_final"] == pytest.approx(doc["msi_pct_max"])  # still rising after 20 min


def test_missing_file_is_a_clean_error(tmp_path):
    proc = run("msdv", str(tmp_path / "nope.csv"), check=False)
    assert proc.returncode == 2 and "No such file" in proc.stderr


def test_ros_install_makes_an_ament_prefix(tmp_path):
    run("ros-install", "--prefix", str(tmp_path))
    assert (tmp_path / "share/ament_index/resource_index/packages/kinetosis_ros").is_file()
    assert (tmp_path / "share/kinetosis_ros/package.xml").is_file()
    exe = tmp_path / "lib/kinetosis_ros/kinetosis_estimator"
    assert os.access(exe, os.X_OK)
    assert exe.read_text().startswith("#!")
    try:
        from ament_index_python.packages import get_package_prefix
    except ImportError:
        pytest.skip("ament_index_python not installed")
    env_prefix = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = str(tmp_path)
    try:
        assert get_package_prefix("kinetosis_ros") == str(tmp_path)
    finally:
        if env_prefix is None:
            del os.environ["AMENT_PREFIX_PATH"]
        else:
            os.environ["AMENT_PREFIX_PATH"] = env_prefix


EXAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples")


def test_shipped_example_csv_scores_like_its_sine():
    """examples/heave_0.2hz_1ms2_10min.csv: 1 m/s^2 at 0.2 Hz for 600 s; |W_f(0.2 Hz)| = 0.992."""
    path = os.path.join(EXAMPLES, "heave_0.2hz_1ms2_10min.csv")
    doc = json.loads(run("msdv", path, "--json").stdout)
    assert doc["samples"] == 12001 and doc["resampled"] is False
    assert doc["msdv_z"] == pytest.approx(np.sqrt(0.5) * 0.992 * np.sqrt(600.0), rel=0.01)
    bos = json.loads(run("bos-bles", path, "--json").stdout)
    assert 0 < bos["msi_pct_final"] < 80


@pytest.mark.parametrize("body,message", [
    ("t,az\n0,1\n0.1,\n", "line 3, column 'az': empty cell"),
    ("t,az\n0,1\n,2\n", "line 3, column 't': empty cell"),
    ("t,az\n0,1\n0.1,abc\n", "line 3, column 'az': not a number: 'abc'"),
    ("t,az\n0,1\n0.1\n", "line 3: 1 field(s), the header has 2"),
])
def test_unreadable_cell_is_named_by_line_and_column(tmp_path, body, message):
    path = tmp_path / "cells.csv"
    path.write_text(body)
    proc = run("msdv", str(path), check=False)
    assert proc.returncode == 2 and message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and "could not convert" not in proc.stderr


def test_pitch_sweep_with_in1_and_vertical_sweep_json(tmp_path):
    # Issue 10: --model all adds IN1's MSI to Fig. 3; vertical-sweep gives both models' peaks.
    png = tmp_path / "fig3_in1.png"
    doc = json.loads(run("pitch-sweep", "--json", "--model", "all", "--fmin", "0.1", "--fmax", "0.4",
                         "--points", "4", "--duration", "300", "--dt", "0.02", "--plot", str(png)).stdout)
    assert len(doc["msi_in1_pct"]) == len(doc["fmss_nonlinear"]) == len(doc["freq_hz"])
    assert 0.1 <= doc["peak_hz_in1"] <= 0.4 and doc["models"] == ["linear", "nonlinear", "in1"]
    assert png.stat().st_size > 10000
    only = json.loads(run("pitch-sweep", "--json", "--model", "in1", "--fmin", "0.1", "--fmax", "0.4",
                          "--points", "3", "--duration", "120", "--dt", "0.05").stdout)
    assert "fmss_linear" not in only and len(only["msi_in1_pct"]) == len(only["freq_hz"])
    vpng = tmp_path / "vertical.png"
    v = json.loads(run("vertical-sweep", "--json", "--points", "6", "--duration", "300",
                       "--dt", "0.05", "--plot", str(vpng)).stdout)
    assert set(v["peak_hz"]) == {"nonlinear", "in1"} and len(v["msi_in1_pct"]) == 6
    assert all(0.05 <= f <= 1.0 for f in v["peak_hz"].values())
    assert vpng.stat().st_size > 10000
    bad = run("vertical-sweep", "--fmax", "20", "--dt", "0.05", check=False)
    assert bad.returncode == 2 and "4 samples per period" in bad.stderr
