"""The whole node graph as separate processes over real DDS (``kinetosis graph``).

One lock-step run of a simulated minute is shared by the tests of this module; the claims and
where their expected values come from:

* every topic of the graph is in the bag with the expected count and monotonic stamps
  (counted independently with rosbags);
* the loop is closed (every /controls sample answers the /odom sample with the same stamp) and
  stable (attitudes stay bounded);
* the estimator's live FMSS equals the offline core run on the recorded IMU messages;
* the lock-step FMSS equals the flight core's closed-loop study for the same preset and seed
  within 1 % (issue 4).
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ros_fixtures import isolated_ros_env, reserve_domain_id

DURATION_S = 60.0
RATE_HZ = 100.0
PRESET = "new"
SEED = 1
N_SAMPLES = int(DURATION_S * RATE_HZ) + 1


def _run_graph(tmp, *args):
    """``kinetosis graph ARGS --json`` on a domain of its own."""
    domain, lock = reserve_domain_id()
    try:
        return subprocess.run(
            [sys.executable, "-m", "kinetosis_ros.cli.main", "graph", *args, "--json"],
            env=isolated_ros_env(domain), capture_output=True, text=True, timeout=300, cwd=tmp)
    finally:
        lock.close()


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("graph")
    bag = tmp / "bag"
    out = _run_graph(tmp, "--duration", str(DURATION_S), "--preset", PRESET, "--seed", str(SEED),
                     "--rate", str(RATE_HZ), "--lockstep", "--record", str(bag))
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout), bag


@pytest.fixture(scope="module")
def bag_messages(lockstep_run):
    from rosbags.highlevel import AnyReader

    _, bag = lockstep_run
    rows = {}
    with AnyReader([Path(bag)]) as reader:
        for conn, t, raw in reader.messages():
            rows.setdefault(conn.topic, []).append((t, conn.msgtype, raw))
        decode = reader.deserialize
        decoded = {topic: [decode(raw, mt) for _, mt, raw in rows[topic]]
                   for topic in ("/imu", "/odom", "/controls", "/kinetosis/fmss/nonlinear",
                                 "/kinetosis/fmss/linear")}
    stamps = {topic: np.array([t for t, _, _ in r]) for topic, r in rows.items()}
    return stamps, decoded


def test_bag_has_every_topic_with_monotonic_stamps(lockstep_run, bag_messages):
    summary, _ = lockstep_run
    stamps, _ = bag_messages
    per_sample = ["/clock", "/odom", "/imu", "/accel", "/controls",
                  "/kinetosis/conflict/nonlinear", "/kinetosis/conflict/linear",
                  "/kinetosis/fmss/nonlinear", "/kinetosis/fmss/linear"]
    for topic in per_sample:
        assert len(stamps[topic]) == N_SAMPLES, (topic, summary)
        assert summary["topics"][topic] == N_SAMPLES
        # lock-step stamps are exactly k / rate
        np.testing.assert_array_equal(stamps[topic], np.arange(N_SAMPLES) * 10_000_000)
    # Diagnostics follow the input stamps: one per simulated second, at t = 1, 2, ... 60 s.
    np.testing.assert_array_equal(stamps["/diagnostics"],
                                  np.arange(1, int(DURATION_S) + 1) * 1_000_000_000)
    for topic, t in stamps.items():
        assert np.all(np.diff(t) >= 0), topic


def test_loop_closed_and_stable(lockstep_run, bag_messages):
    from kinetosis_ros.io.ros_messages import stamp_to_ns

    summary, _ = lockstep_run
    _, msgs = bag_messages
    odom = [stamp_to_ns(m.header.stamp) for m in msgs["/odom"]]
    controls = [stamp_to_ns(m.header.stamp) for m in msgs["/controls"]]
    assert controls == odom
    assert list(msgs["/controls"][0].name) == ["collective", "lateral", "longitudinal", "pedal"]
    u = np.array([m.position for m in msgs["/controls"]])
    assert np.all(np.isfinite(u)) and np.abs(u).max() < 100.0   # within the control travel
    assert summary["stable"]
    assert max(summary["attitude_max_deg"]["phi"], summary["attitude_max_deg"]["theta"]) < 20.0


def test_estimator_fmss_equals_offline_core_on_recorded_imu(lockstep_run, bag_messages):
    from kinetosis_ros.io.ros_messages import imu_messages_to_arrays
    from kinetosis_ros.models.pipeline import fmss_from_imu

    summary, _ = lockstep_run
    _, msgs = bag_messages
    imu = imu_messages_to_arrays(msgs["/imu"])
    for model in ("nonlinear", "linear"):
        offline = fmss_from_imu(imu.specific_force_flu, imu.angular_velocity_flu,
                                imu.orientation_xyzw, 1.0 / RATE_HZ, model=model).fmss
        live = np.array([m.vector.x for m in msgs[f"/kinetosis/fmss/{model}"]])
        np.testing.assert_allclose(live, offline, rtol=1e-9, atol=1e-15)
        assert summary["fmss_final"][model] == pytest.approx(offline[-1], rel=1e-12)


def test_lockstep_fmss_within_1pct_of_core_study(lockstep_run):
    from kinetosis_ros.contract import PRESET_NAMES
    from kinetosis_ros.flight import study
    from kinetosis_ros.flight.design import design_preset
    from kinetosis_ros.flight.turbulence import ceti_table

    summary, _ = lockstep_run
    designs = [design_preset(p) for p in PRESET_NAMES]
    core = study.simulate_fmss(designs, ceti_table(designs[0].plant, "medium"),
                               duration_s=DURATION_S, seeds=(SEED,), dt_s=1.0 / RATE_HZ,
                               linear=True)
    i = PRESET_NAMES.index(PRESET)
    assert summary["fmss_final"]["nonlinear"] == pytest.approx(float(core.fmss_final[i][0]),
                                                               rel=0.01)
    assert summary["fmss_final"]["linear"] == pytest.approx(
        float(core.fmss_linear_final[i][0]), rel=0.01)


def test_realtime_graph_runs_at_wall_clock(tmp_path):
    """Real-time mode: a few wall seconds, the loop still closed and every stream present."""
    out = _run_graph(tmp_path, "--duration", "3", "--preset", "aggressive")
    assert out.returncode == 0, out.stderr[-3000:]
    summary = json.loads(out.stdout)
    assert summary["bag"] is None and not summary["lockstep"]
    for topic in ("/odom", "/imu", "/accel", "/controls", "/kinetosis/fmss/nonlinear",
                  "/kinetosis/fmss/linear", "/diagnostics"):
        assert summary["topics"][topic] > 0, topic
    assert "/clock" not in summary["topics"]
    # The estimator answered the last IMU sample: its final FMSS is the one it published last.
    assert summary["fmss_final"] == summary["fmss_final_live"]
    assert summary["stable"] and summary["ok"]


def test_graph_rejects_existing_record_dir(tmp_path):
    out = subprocess.run([sys.executable, "-m", "kinetosis_ros.cli.main", "graph", "--duration",
                          "1", "--record", str(tmp_path)], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and "exists already" in out.stderr


def test_ctrl_c_stops_every_node_and_keeps_the_bag(tmp_path):
    """SIGINT to `kinetosis graph` mid-run: exit 130, no node left running, bag closed."""
    import signal
    import time

    from rosbags.highlevel import AnyReader

    bag = tmp_path / "bag"
    domain, lock = reserve_domain_id()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "kinetosis_ros.cli.main", "graph", "--duration", "600",
             "--lockstep", "--turbulence", "none", "--record", str(bag)],
            env=isolated_ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True, cwd=tmp_path)
        try:
            seen = []
            while not seen or "graph up" not in seen[-1]:   # "graph up, starting plant_sim"
                seen.append(proc.stderr.readline())
                assert seen[-1], "".join(seen)             # EOF: the graph ended early
            mcap = bag / "bag.mcap"
            deadline = time.monotonic() + 60
            while (not mcap.exists() or mcap.stat().st_size < 50_000) and \
                    time.monotonic() < deadline:
                time.sleep(0.2)                # wait until data is flowing into the bag
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=120)
            assert code == 130, f"exit {code}: {proc.stderr.read()[-3000:]}"
        finally:
            if proc.poll() is None:
                proc.kill()
    finally:
        lock.close()
    left = subprocess.run(["pgrep", "-f", str(bag)], capture_output=True, text=True)
    assert left.stdout.strip() == "", f"node processes left: {left.stdout}"
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts["/imu"] > 0 and counts["/controls"] > 0
