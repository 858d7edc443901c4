"""The synthesised design flies in the ROS 2 graph (issue 11): ``kinetosis synthesize --out
gains.yaml`` then ``kinetosis graph --lockstep --params gains.yaml``; the lock-step FMSS equals
the flight core's study of the same gains within 1 % (as the preset's lock-step test in
test_nodes_graph.py).

The synthesis runs in the paper's setting (no actuator, no delay), because the graph's plant has
neither: the graph then flies exactly the loop the synthesis studied.  Reduced for time (pitch
only, a few generations, one seed of 60 s): the claim is about the parameter path, not the
optimum.
"""
import json
import subprocess
import sys

import pytest
import yaml

from ros_fixtures import isolated_ros_env, reserve_domain_id

DURATION_S = 60.0
RATE_HZ = 100.0
SEED = 1


def _cli(tmp, *args, env=None):
    return subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", *args],
                          capture_output=True, text=True, timeout=600, cwd=tmp, env=env)


def test_graph_flies_the_synthesised_gains_and_matches_the_study(tmp_path):
    from kinetosis_ros.contract import AXES
    from kinetosis_ros.flight import study
    from kinetosis_ros.flight.acah import Gains
    from kinetosis_ros.flight.design import ACAHDesign, design_preset
    from kinetosis_ros.flight.turbulence import ceti_table

    out = _cli(tmp_path, "synthesize", "--free", "pitch", "--maxiter", "4", "--seeds", "1",
               "--duration", "120", "--out", "gains.yaml", "--json")
    assert out.returncode == 0, out.stderr[-3000:]
    doc = json.loads(out.stdout)
    params = yaml.safe_load((tmp_path / "gains.yaml").read_text())
    ros = params["acah_controller"]["ros__parameters"]
    assert ros["preset"] == "aggressive" and ros["kd"][2] > 0       # PID pitch

    domain, lock = reserve_domain_id()
    try:
        graph = _cli(tmp_path, "graph", "--duration", str(DURATION_S), "--seed", str(SEED),
                     "--rate", str(RATE_HZ), "--lockstep", "--params", "gains.yaml", "--json",
                     env=isolated_ros_env(domain))
    finally:
        lock.close()
    assert graph.returncode == 0, graph.stderr[-3000:]
    summary = json.loads(graph.stdout)
    assert summary["preset"] == "aggressive"                 # from the file, not the default
    assert summary["controller_gains"]["kp"] == pytest.approx(ros["kp"], rel=1e-12)

    base = design_preset("aggressive")
    gains = {a: Gains(doc["design"][a]["kp"], doc["design"][a]["ki"], doc["design"][a]["kd"],
                      doc["design"][a]["tf_s"]) for a in AXES}
    synthesised = ACAHDesign(name="synthesised", targets_rad_s=base.targets_rad_s, gains=gains,
                             decoupling=base.decoupling, plant=base.plant)
    core = study.simulate_fmss([synthesised], ceti_table(base.plant, "medium"),
                               duration_s=DURATION_S, seeds=(SEED,), dt_s=1.0 / RATE_HZ,
                               linear=True)
    assert summary["fmss_final"]["nonlinear"] == pytest.approx(float(core.fmss_final[0][0]),
                                                               rel=0.01)
    assert summary["fmss_final"]["linear"] == pytest.approx(float(core.fmss_linear_final[0][0]),
                                                            rel=0.01)
    # and the synthesised gains differ from the preset's: the file took effect
    assert gains["pitch"].kp != pytest.approx(base.gains["pitch"].kp, rel=1e-3)


def test_graph_refuses_a_file_that_is_not_a_parameter_file(tmp_path):
    (tmp_path / "bad.yaml").write_text("- just\n- a list\n")
    out = _cli(tmp_path, "graph", "--duration", "1", "--params", "bad.yaml")
    assert out.returncode == 2 and "not a ROS parameter file" in out.stderr
