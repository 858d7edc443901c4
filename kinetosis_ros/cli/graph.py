"""``kinetosis graph``: run the closed-loop node graph (one process per node) and summarise it.

Processes: ``recorder``, ``kinetosis_estimator``, ``acah_controller``, then ``plant_sim`` once
the others are discovered; the graph ends when the plant has simulated ``--duration`` seconds,
the estimator has answered the last IMU sample and the recorder has drained its queues.  Every
process is stopped (SIGINT, then SIGTERM, then SIGKILL) whatever happens.

The summary comes from the recorded bag (a temporary one without ``--record``): message count
per topic, final FMSS per model (last ``/kinetosis/fmss/<model>`` sample), peak attitudes and
the per-topic stamp order.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from kinetosis_ros.contract import (MODEL_NAMES, PRESET_NAMES, TOPIC_ACCEL, TOPIC_CLOCK,
                                    TOPIC_CONTROLS, TOPIC_DIAGNOSTICS, TOPIC_IMU, TOPIC_ODOM,
                                    TURBULENCE_LEVELS, absolute, graph_topics, model_topic)
from kinetosis_ros.cli.output import sig
from kinetosis_ros.errors import InputError

NODE_MODULE = "kinetosis_ros.nodes.{}"

GRAPH_TOPICS = graph_topics()
"""Topics of the graph and their types (docs/ros.md has the full table)."""

STABLE_ATTITUDE_DEG = 45.0
"""The loop counts as stable when |phi| and |theta| stay below this (a hover ACAH at medium
turbulence stays within a few degrees)."""

HELP_DESCRIPTION = """\
Run the closed-loop node graph, one process per node: recorder, kinetosis_estimator,
acah_controller, then plant_sim once the others are discovered. The run ends when the plant
has simulated --duration seconds, the estimator has answered the last IMU sample and the
recorder has drained its queues; every process is stopped (SIGINT, SIGTERM, SIGKILL) whatever
happens. The summary comes from the recorded bag: messages per topic, final FMSS per model,
peak attitudes and the stamp order of every topic."""

HELP_EXAMPLE = """\
examples:
  kinetosis graph --duration 60 --lockstep --record out/graph_bag   # deterministic, ~20 s
  kinetosis graph --duration 600 &  kinetosis monitor               # real time, watch it live"""


def _fmss_topic(model):
    return absolute(model_topic("fmss", model))


MAX_QOS_DEPTH = 100_000
"""Upper limit of the nodes' ``qos_depth`` parameter."""
RECORDER_DRAIN_S = 30.0
"""The recorder's ``drain_max_s`` in the graph: everything it was sent goes into the bag."""

def register(subparsers):
    p = subparsers.add_parser(
        "graph", help="run plant_sim, acah_controller, kinetosis_estimator and recorder as ROS 2 "
        "processes over DDS and summarise the run",
        description=HELP_DESCRIPTION, epilog=HELP_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--duration", type=float, required=True, metavar="S",
                   help="simulated duration, s")
    p.add_argument("--preset", default=None, choices=PRESET_NAMES,
                   help="ACAH design (default: the parameter file's acah_controller preset, "
                   "else new)")
    p.add_argument("--seed", type=int, default=1, help="turbulence seed (default 1)")
    p.add_argument("--turbulence", default="medium", choices=TURBULENCE_LEVELS,
                   help="CETI turbulence level (default medium)")
    p.add_argument("--lockstep", action="store_true",
                   help="deterministic lock-step mode driven by /clock (as fast as possible); "
                   "default real time")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                   help="plant / control / IMU rate (default 100)")
    p.add_argument("--record", metavar="BAG_DIR", help="keep the rosbag2 MCAP bag here "
                   "(must not exist)")
    p.add_argument("--compress", action="store_true", help="zstd-compress the MCAP chunks")
    p.add_argument("--params-file", "--params", metavar="YAML",
                   help="ROS parameter file passed to every node (the values this command sets "
                   "from its options take precedence), e.g. the acah_controller gains of "
                   "`kinetosis synthesize --out gains.yaml`")
    p.add_argument("--log-dir", metavar="DIR", help="keep the node logs here")
    p.add_argument("--timeout", type=float, default=0.0, metavar="S",
                   help="wall-clock limit (default: 120 s + 4x the duration)")
    p.add_argument("--view", action="store_true",
                   help="also run foxglove_view: watch the graph live in Foxglove at "
                   "ws://VIEW_HOST:VIEW_PORT (Lichtblick: VIEW_PORT+1); see `kinetosis view`")
    p.add_argument("--view-host", default="127.0.0.1",
                   help="with --view: bind address (default 127.0.0.1; 0.0.0.0 for the network)")
    p.add_argument("--view-port", type=int, default=8765,
                   help="with --view: foxglove.sdk.v1 port (default 8765)")
    p.add_argument("--json", action="store_true", help="print only the JSON summary on stdout")
    p.set_defaults(func=run)


def run(args):
    if not (args.duration > 0):
        raise InputError(f"--duration must be positive, got {args.duration}")
    if not (args.rate > 0):
        raise InputError(f"--rate must be positive, got {args.rate}")
    if args.record and Path(args.record).exists():
        raise InputError(f"--record {args.record}: exists already (not overwriting)")
    if args.params_file and not Path(args.params_file).is_file():
        raise InputError(f"--params-file {args.params_file}: no such file")
    args.controller_params = controller_parameters(args.params_file)
    if args.preset is None:
        args.preset = args.controller_params.get("preset", "new")
    work = Path(tempfile.mkdtemp(prefix="kinetosis_graph_"))
    log_dir = Path(args.log_dir) if args.log_dir else work / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    bag = Path(args.record).resolve() if args.record else work / "bag"
    ok = False
    try:
        live = run_graph(args, bag, log_dir)
        summary = summarise(args, bag, live)
        ok = summary["ok"]
    finally:
        if not args.log_dir and ok:
            shutil.rmtree(log_dir, ignore_errors=True)
        elif not ok:
            print(f"kinetosis graph: node logs in {log_dir}", file=sys.stderr)
        if not args.record:
            shutil.rmtree(work / "bag", ignore_errors=True)
        if ok or args.log_dir:
            shutil.rmtree(work, ignore_errors=True)
    summary["bag"] = str(bag) if args.record else None
    if args.json:
        from kinetosis_ros.cli.output import emit_json

        emit_json(summary)
    else:
        print_summary(summary)
    return 0 if summary["ok"] else 1


# ---------------------------------------------------------------------------------------------
def controller_parameters(path):
    """acah_controller's ``ros__parameters`` in a ROS parameter file ({} without one); a file
    that is not a parameter file is refused here rather than by every node."""
    if not path:
        return {}
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise InputError(f"--params-file {path}: not readable YAML ({exc})") from None
    if not isinstance(doc, dict):
        raise InputError(f"--params-file {path}: not a ROS parameter file (no node mapping)")
    for key in ("acah_controller", "/acah_controller"):
        section = doc.get(key)
        if isinstance(section, dict):
            return dict(section.get("ros__parameters") or {})
    return {}


def node_params(args, name, bag):
    """ROS parameters of each node for this run."""
    common = {"use_sim_time": bool(args.lockstep)}
    # Lock-step: the plant does not wait for the estimator and the recorder, so their queues
    # hold the whole run, up to the parameters' limit (1000 s at 100 Hz; a longer run was
    # refused); a loss beyond it would show in the bag's per-topic counts.
    depth = min(MAX_QOS_DEPTH, max(1000, int(args.duration * args.rate) + 100)) \
        if args.lockstep else 1000
    if name == "recorder":
        # drain_max_s: the graph stops the recorder once the run is complete and wants every
        # message, also when the recorder is seconds behind (a 1 h lock-step soak was: with the
        # default 1 s drain, its last 2.7 s of estimator and controller outputs were cut).
        return {**common, "output": str(bag), "stamp_source": "header", "qos_depth": depth,
                "drain_max_s": RECORDER_DRAIN_S,
                "compression": "zstd" if args.compress else "none",
                "topic_types": [f"{t}={m}" for t, m in GRAPH_TOPICS.items()]}
    if name == "kinetosis_estimator":
        return {**common, "input_qos": "reliable", "sample_rate_hz": float(args.rate),
                "qos_depth": depth}
    if name == "acah_controller":
        # Lock-step: the plant waits for the controller, a stall is the machine's, not a fault.
        return {**common, "preset": args.preset, "rate_hz": float(args.rate), "qos_depth": depth,
                "input_timeout_s": 10.0 if args.lockstep else 0.5}
    if name == "foxglove_view":
        return {**common, "host": args.view_host, "port": int(args.view_port),
                "qos_depth": depth}
    if name == "plant_sim":
        return {"rate_hz": float(args.rate), "duration_s": float(args.duration),
                "lockstep": bool(args.lockstep), "seed": int(args.seed),
                "turbulence": args.turbulence, "qos_depth": depth,
                # with --view, foxglove_view subscribes to every topic too: the viewer sees
                # the run from its first sample
                "wait_subscribers": [f"{t}:{n + bool(args.view)}" for t, n in
                                     [("odom", 2), ("imu", 3), ("accel", 1)]
                                     + ([("clock", 3)] if args.lockstep else [])]}
    raise KeyError(name)


def _start(name, args, bag, log_dir, env):
    from kinetosis_ros.processes import ManagedProcess, node_command

    extra = ["--params-file", str(Path(args.params_file).resolve())] if args.params_file else []
    argv = node_command(NODE_MODULE.format(name), node_params(args, name, bag), extra)
    return ManagedProcess(argv, env, log_dir / f"{name}.log", name)


class _Watcher:
    """The launcher's own node: sees the graph come up and the last IMU / FMSS samples."""

    def __init__(self, n_expected):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        from kinetosis_ros.io.ros_messages import message_class
        from kinetosis_ros.nodes.qos import reliable_qos

        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        # Without rclpy's handlers: Ctrl-C is Python's KeyboardInterrupt here, which stops the
        # nodes and exits 130.  rclpy's handler only shut this context down, the spin returned
        # quietly and the run went on to fail (exit 1) instead.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("kinetosis_graph", context=self.context)
        self.last_imu_ns = None
        self.n_imu = 0
        self.first_imu_wall = self.last_imu_wall = None
        self.fmss = {m: (None, None) for m in MODEL_NAMES}
        self.n_expected = int(n_expected)
        qos = reliable_qos(max(1000, self.n_expected + 100))  # never drop while lagging
        imu = absolute(TOPIC_IMU)
        self.node.create_subscription(message_class(GRAPH_TOPICS[imu]), imu,
                                      self.on_imu, qos, raw=True)
        for m in MODEL_NAMES:
            self.node.create_subscription(
                message_class(GRAPH_TOPICS[_fmss_topic(m)]), _fmss_topic(m),
                lambda msg, m=m: self.on_fmss(m, msg), qos)
        from rclpy.executors import SingleThreadedExecutor

        from kinetosis_ros.nodes.lifecycle import Lifecycle

        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lifecycle = Lifecycle(self.node, self.executor)

    def on_imu(self, data):
        from kinetosis_ros.io.cdr import cdr_header_stamp_ns

        self.last_imu_ns = cdr_header_stamp_ns(data)
        self.n_imu += 1
        now = time.monotonic()
        self.first_imu_wall = self.first_imu_wall or now
        self.last_imu_wall = now

    def on_fmss(self, model, msg):
        from kinetosis_ros.io.ros_messages import stamp_to_ns

        self.fmss[model] = (stamp_to_ns(msg.header.stamp), float(msg.vector.x))

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        self.lifecycle.spin_until(lambda: time.monotonic() >= deadline,
                                  timeout_s=min(0.05, seconds))

    def graph_ready(self, lockstep):
        n = self.node
        subs = {absolute(TOPIC_ODOM): 2, absolute(TOPIC_IMU): 3, absolute(TOPIC_ACCEL): 1,
                absolute(TOPIC_CONTROLS): 1, TOPIC_DIAGNOSTICS: 1,
                **{_fmss_topic(m): 2 for m in MODEL_NAMES},
                **{absolute(model_topic("conflict", m)): 1 for m in MODEL_NAMES}}
        if lockstep:
            subs[TOPIC_CLOCK] = 3
        pubs = [absolute(TOPIC_CONTROLS), TOPIC_DIAGNOSTICS, *map(_fmss_topic, MODEL_NAMES)]
        return (all(n.count_subscribers(t) >= c for t, c in subs.items())
                and all(n.count_publishers(t) >= 1 for t in pubs))

    def estimator_caught_up(self):
        """Every IMU sample of the run seen, and both models answered the last one."""
        return (self.n_imu >= self.n_expected and self.last_imu_ns is not None
                and all(self.fmss[m][0] == self.last_imu_ns for m in MODEL_NAMES))

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def run_graph(args, bag, log_dir):
    """Start the processes, run, stop them; returns what the launcher saw live."""
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    timeout = args.timeout or (120.0 + 4.0 * args.duration)
    t_start = time.monotonic()
    procs = {}
    watcher = None
    live = {"plant_exit": None, "caught_up": False}
    say = (lambda msg: print(f"kinetosis graph: {msg}", file=sys.stderr))
    try:
        watcher = _Watcher(expected_samples(args))
        for name in ("recorder", "kinetosis_estimator", "acah_controller") + \
                (("foxglove_view",) if args.view else ()):
            procs[name] = _start(name, args, bag, log_dir, env)

        def check_alive():
            for name, p in procs.items():
                if p.poll() is not None and name != "plant_sim":
                    raise InputError(f"node {name} exited early (code {p.poll()}):\n{p.tail()}")

        while not watcher.graph_ready(args.lockstep):
            check_alive()
            if time.monotonic() - t_start > min(timeout, 90.0):
                raise InputError("the nodes did not discover each other within 90 s (check "
                                 "ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE)")
            watcher.spin_for(0.1)
        say("graph up, starting plant_sim")
        procs["plant_sim"] = _start("plant_sim", args, bag, log_dir, env)
        t_loop = time.monotonic()
        while procs["plant_sim"].poll() is None:
            check_alive()
            if time.monotonic() - t_start > timeout:
                raise InputError(f"run did not finish within {timeout:g} s wall time")
            watcher.spin_for(0.2)
        live["plant_exit"] = procs["plant_sim"].poll()
        live["plant_wall_s"] = time.monotonic() - t_loop
        if live["plant_exit"] != 0:
            # The run is cut short or failed: no reason to wait for the estimator to catch up
            # with samples the plant never published (and the estimator is not to blame).
            live["failure"] = plant_failure(live["plant_exit"])
            say(f"{live['failure']}:\n{procs['plant_sim'].tail()}")
        else:
            deadline = time.monotonic() + 30.0
            while not watcher.estimator_caught_up() and time.monotonic() < deadline:
                check_alive()
                watcher.spin_for(0.1)
        live["caught_up"] = watcher.estimator_caught_up()
        if not live["caught_up"] and live["plant_exit"] == 0:
            n_expected = expected_samples(args)
            live["failure"] = (
                "the estimator did not answer the last IMU sample within 30 s"
                if watcher.n_imu >= n_expected else
                f"plant_sim ended (exit 0) after {watcher.n_imu} of {n_expected} IMU samples "
                "(stopped during its start-up?)")
            say(live["failure"])
        live["imu_seen"] = watcher.n_imu
        if watcher.n_imu > 1:  # wall time from the first to the last sample of the loop
            live["loop_wall_s"] = watcher.last_imu_wall - watcher.first_imu_wall
        live["fmss_live"] = {m: watcher.fmss[m][1] for m in MODEL_NAMES}
        live["exit_codes"] = stop_graph(procs)
        live["exit_codes"]["plant_sim"] = live["plant_exit"]
        live["wall_time_s"] = time.monotonic() - t_start
        return live
    finally:
        stop_graph(procs)
        if watcher is not None:
            watcher.close()


def plant_failure(code):
    """What a non-zero exit code of plant_sim means (see flight.sampled.SampledRun.exit_code)."""
    import signal

    if code is not None and code > 128:
        return f"plant_sim was interrupted ({signal.Signals(code - 128).name}) before the end " \
               "of the run"
    if code is not None and code < 0:
        return f"plant_sim was killed ({signal.Signals(-code).name})"
    return f"plant_sim failed (exit {code})"


def stop_graph(procs, timeout=5.0):
    """Stop the sources together, then the recorder (it writes what they sent and closes the
    bag, given up to :data:`RECORDER_DRAIN_S` before SIGTERM); ``{name: exit code}`` of those
    that were still running."""
    from kinetosis_ros.processes import stop_processes

    codes = {}
    try:
        codes.update(stop_processes([p for n, p in procs.items() if n != "recorder"], timeout))
    finally:
        if "recorder" in procs:
            codes.update(stop_processes([procs["recorder"]], RECORDER_DRAIN_S + timeout))
    return codes


# ---------------------------------------------------------------------------------------------
def read_bag_summary(bag):
    """Per-topic counts and stamp order, last FMSS per model, peak attitudes, last diagnostics."""
    import numpy as np
    from rosbags.highlevel import AnyReader

    from kinetosis_ros.models.frames import euler_from_quaternion_enu_flu
    from kinetosis_ros.io.ros_messages import typed_diagnostic_values

    if not (Path(bag) / "metadata.yaml").exists():
        raise InputError(f"bag {bag} has no metadata.yaml (recorder did not close it; "
                         f"`recorder --repair {bag}` rebuilds it)")
    counts, last, monotonic = {}, {}, True
    fmss, attitude, diagnostics = {}, [], {}
    with AnyReader([Path(bag)]) as reader:
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        want = {absolute(TOPIC_ODOM), TOPIC_DIAGNOSTICS, *map(_fmss_topic, MODEL_NAMES)}
        for conn, t, raw in reader.messages():
            if t < last.get(conn.topic, -1):
                monotonic = False
            last[conn.topic] = t
            if conn.topic not in want:
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == absolute(TOPIC_ODOM):
                o = msg.pose.pose.orientation
                attitude.append((o.x, o.y, o.z, o.w))
            elif conn.topic == TOPIC_DIAGNOSTICS:
                for s in msg.status:
                    diagnostics[s.name] = {"level": int(s.level), "message": s.message,
                                           "values": typed_diagnostic_values(
                                               {kv.key: kv.value for kv in s.values})}
            else:
                fmss[conn.topic.rsplit("/", 1)[-1]] = float(msg.vector.x)
    euler = euler_from_quaternion_enu_flu(np.array(attitude)) if attitude else np.zeros((1, 3))
    peak = np.degrees(np.abs(euler).max(axis=0))
    return {"topics": counts, "stamps_monotonic": monotonic, "fmss_final": fmss,
            "attitude_max_deg": {"phi": float(peak[0]), "theta": float(peak[1]),
                                 "psi": float(peak[2])},
            "diagnostics": diagnostics}


def expected_samples(args):
    """Samples plant_sim publishes: t = 0, 1/rate, ..., duration."""
    return int(round(args.duration * args.rate)) + 1


def summarise(args, bag, live):
    info = read_bag_summary(bag)
    n_expected = expected_samples(args)
    stable = max(info["attitude_max_deg"]["phi"], info["attitude_max_deg"]["theta"]) \
        < STABLE_ATTITUDE_DEG
    ok = (live["plant_exit"] == 0 and live["caught_up"] and stable
          and all(m in info["fmss_final"] for m in MODEL_NAMES))
    sim_s = (n_expected - 1) / args.rate
    return {
        "ok": bool(ok),
        "failure": live.get("failure") or (None if ok else "unstable loop or missing FMSS"),
        "preset": args.preset, "seed": args.seed, "turbulence": args.turbulence,
        "controller_gains": {k: getattr(args, "controller_params", {}).get(k)
                             for k in ("kp", "ki", "kd")
                             if k in getattr(args, "controller_params", {})} or None,
        "lockstep": bool(args.lockstep), "duration_s": args.duration, "rate_hz": args.rate,
        "samples_expected": n_expected, "samples_recorded": info["topics"].get("/imu", 0),
        "fmss_final": info["fmss_final"], "fmss_final_live": live.get("fmss_live"),
        "topics": info["topics"], "stamps_monotonic": info["stamps_monotonic"],
        "attitude_max_deg": info["attitude_max_deg"], "stable": bool(stable),
        "estimator": info["diagnostics"].get("kinetosis_estimator: input", {}).get("values"),
        "exit_codes": live.get("exit_codes"),
        "wall_time_s": live.get("wall_time_s"),
        "loop_wall_s": live.get("loop_wall_s"),
        "plant_process_wall_s": live.get("plant_wall_s"),
        "sim_speed_x": sim_s / live["loop_wall_s"] if live.get("loop_wall_s") else None,
    }


def print_summary(s):
    lines = [
        f"kinetosis graph: preset {s['preset']}, seed {s['seed']}, turbulence {s['turbulence']}, "
        f"{'lock-step' if s['lockstep'] else 'real time'}, {s['duration_s']:g} s at "
        f"{s['rate_hz']:g} Hz",
        "FMSS final: " + ", ".join(f"{m} {sig(v)}" for m, v in s["fmss_final"].items()),
        f"attitude max: phi {s['attitude_max_deg']['phi']:.2f} deg, theta "
        f"{s['attitude_max_deg']['theta']:.2f} deg ({'stable' if s['stable'] else 'UNSTABLE'})",
        f"wall time {s['wall_time_s']:.1f} s (loop {s['loop_wall_s']:.1f} s, "
        f"{s['sim_speed_x']:.2f}x real time)" if s.get("loop_wall_s") else "",
        "topics:",
        *(f"  {t:32s} {n:7d}" for t, n in sorted(s["topics"].items())),
        f"bag: {s['bag']}" if s["bag"] else "bag: not kept (use --record DIR)",
        "ok" if s["ok"] else f"FAILED: {s.get('failure')}",
    ]
    print("\n".join(line for line in lines if line))
