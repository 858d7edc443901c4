"""``kinetosis simulate``: motion CSVs through IN1 and the paper's model, as a user runs it."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from kinetosis_ros.cli.main import main
from kinetosis_ros.models.frames import head_inputs_from_rates
from kinetosis_ros.models.svc_in1 import IN1SVC
from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "vertical_0p2hz.csv"
HEADER = "t,wx,wy,wz,fx,fy,fz"


def write_motion(path, t, w, f, header=HEADER):
    np.savetxt(path, np.column_stack([t, w, f]), delimiter=",", header=header, comments="",
               fmt="%.9g")
    return str(path)


def run_main(capsys, *args):
    code = main(["simulate", *map(str, args)])
    out, err = capsys.readouterr()
    return code, out, err


def test_example_csv_end_to_end_both_models_agree_with_the_library(tmp_path):
    png = tmp_path / "sim.png"
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "simulate", str(EXAMPLE),
                           "--model", "all", "--json", "--plot", str(png)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    data = np.loadtxt(EXAMPLE, delimiter=",", skiprows=1)
    dt = 0.1
    w, f = data[:, 1:4], data[:, 4:7]
    assert doc["samples"] == len(data) and doc["duration_s"] == pytest.approx(600.0)
    in1 = IN1SVC().simulate_specific_force(f, w, dt)
    paper = NonlinearSVC().simulate(head_inputs_from_rates(f, w, dt), dt)
    assert doc["models"]["in1"]["msi_final_pct"] == pytest.approx(in1.msi_pct[-1], rel=1e-9)
    assert doc["models"]["paper"]["fmss_final"] == pytest.approx(paper.fmss[-1], rel=1e-9)
    assert doc["models"]["in1"]["conflict_max"] == pytest.approx(
        np.linalg.norm(in1.conflict_head, axis=-1).max(), rel=1e-9)
    assert doc["models"]["in1"]["msi_final_pct"] > 1.0 and doc["models"]["paper"]["fmss_final"] > 0.1
    assert png.stat().st_size > 10_000


def test_reference_case_b_through_the_cli(tmp_path, capsys):
    # Issue 10 case B (1 h, 100 Hz): MSI 3.285 % in the MATLAB reference (Euler), 2 % for RK4.
    t = np.arange(0.0, 3600.0 + 0.005, 0.01)
    f = np.zeros((t.size, 3))
    f[:, 2] = 9.81 + np.sin(2 * np.pi * 0.1 * t)
    path = write_motion(tmp_path / "B.csv", t, np.zeros_like(f), f)
    for extra, rel in (((), 0.02), (("--integrator", "euler"), 1e-3)):
        code, out, _ = run_main(capsys, path, "--model", "in1", "--json", *extra)
        assert code == 0
        doc = json.loads(out)
        assert doc["model"] == "in1" and doc["samples"] == t.size
        assert doc["msi_final_pct"] == pytest.approx(3.285, rel=rel)
        assert set(doc) >= {"model", "samples", "duration_s", "msi_final_pct", "conflict_max"}


def test_paper_model_json_has_fmss(tmp_path, capsys):
    t = np.arange(0.0, 60.0, 0.05)
    f = np.zeros((t.size, 3))
    f[:, 2] = 9.81 + np.sin(2 * np.pi * 0.2 * t)
    code, out, _ = run_main(capsys, write_motion(tmp_path / "m.csv", t, np.zeros_like(f), f),
                            "--model", "paper", "--json")
    doc = json.loads(out)
    assert code == 0 and doc["model"] == "paper" and doc["fmss_final"] > 0
    assert "msi_final_pct" not in doc


def bad_file(tmp_path, kind):
    t = np.arange(0.0, 20.0, 0.01)
    f = np.tile([0.0, 0.0, 9.81], (t.size, 1))
    w = np.zeros_like(f)
    if kind == "missing column":
        return write_motion(tmp_path / "x.csv", t, w, f[:, :2], header="t,wx,wy,wz,fx,fy"), "fz"
    if kind == "nan":
        f[700, 2] = np.nan
        return write_motion(tmp_path / "x.csv", t, w, f), "NaN"
    if kind == "backwards":
        t[900] = t[898]
        return write_motion(tmp_path / "x.csv", t, w, f), "backwards"
    if kind == "repeated":
        t[900] = t[899]
        return write_motion(tmp_path / "x.csv", t, w, f), "repeated"
    if kind == "jump":
        t[1000:] += 5.0
        return write_motion(tmp_path / "x.csv", t, w, f), "time jump"
    if kind == "text":
        path = tmp_path / "x.csv"
        path.write_text(HEADER + "\n0,0,0,0,0,0,9.81\n0.01,0,0,0,zero,0,9.81\n")
        return str(path), "line 3, column 'fx': not a number: 'zero'"
    if kind == "empty":
        path = tmp_path / "x.csv"
        path.write_text("")
        return str(path), "empty"
    if kind == "absent":
        return str(tmp_path / "nope.csv"), "No such file"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["missing column", "nan", "backwards", "repeated", "jump", "text",
                                  "empty", "absent"])
def test_bad_csv_exits_2_with_the_reason(tmp_path, capsys, kind):
    path, reason = bad_file(tmp_path, kind)
    code, out, err = run_main(capsys, path, "--model", "all", "--json")
    assert code == 2
    assert out == ""
    assert reason in err and "Traceback" not in err


def test_bad_csv_exit_code_as_a_user_sees_it(tmp_path):
    path, reason = bad_file(tmp_path, "jump")
    proc = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "simulate", path, "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and reason in proc.stderr and proc.stdout == ""


cell = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
                 st.sampled_from(["", "nan", "x", "1e999", "-0", "9.81"]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=st.lists(st.lists(cell, min_size=0, max_size=8), min_size=0, max_size=12),
       header=st.sampled_from([HEADER, "t,wx,wy,wz,fx,fy", "a,b", HEADER + ",extra"]))
def test_any_garbage_csv_gives_a_result_or_exit_2_never_a_traceback(tmp_path, capsys, rows, header):
    path = tmp_path / "fuzz.csv"
    path.write_text(header + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    code, out, err = run_main(capsys, path, "--model", "all", "--json")
    assert code in (0, 2), err
    if code == 0:
        doc = json.loads(out)
        for m in doc["models"].values():
            assert np.isfinite(m["conflict_max"])
    else:
        assert out == "" and err.splitlines()[-1].startswith("kinetosis simulate: error:")


finite_or_wild = st.one_of(st.floats(-20.0, 20.0), st.floats(allow_nan=True, allow_infinity=True))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(values=st.lists(st.lists(finite_or_wild, min_size=6, max_size=6), min_size=2, max_size=40),
       steps=st.lists(st.floats(-0.02, 0.5), min_size=40, max_size=40))
def test_well_formed_csv_with_any_values_gives_finite_numbers_or_exit_2(tmp_path, capsys, values, steps):
    t = np.cumsum(steps[:len(values)])
    path = write_motion(tmp_path / "v.csv", t, np.array(values)[:, :3], np.array(values)[:, 3:])
    code, out, err = run_main(capsys, path, "--model", "all", "--json")
    assert code in (0, 2), err
    if code == 0:
        for m in json.loads(out)["models"].values():
            assert all(np.isfinite(v) for v in m.values() if isinstance(v, float))
    else:
        assert out == "" and err.splitlines()[-1].startswith("kinetosis simulate: error:")
