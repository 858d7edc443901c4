"""``kinetosis view [BAG]``: the graph (or a recorded bag) live in Foxglove, no C++ bridge.

Without BAG it runs the ``foxglove_view`` node, which subscribes to the graph's topics as raw
CDR; with BAG it replays the bag's messages with their original timing.  Both serve them
through foxglove-sdk's WebSocket server (``io/foxglove_ws.py``): ``foxglove.sdk.v1`` on
``--port`` for the Foxglove app, ``foxglove.websocket.v1`` (Lichtblick, @foxglove/ws-protocol
clients) on ``--compat-port`` (default ``--port`` + 1).  Open Foxglove, "Open connection",
Foxglove WebSocket, ``ws://HOST:PORT``, and import ``config/foxglove_layout.json``.
"""
from __future__ import annotations

import argparse
import sys
import time

from kinetosis_ros.errors import InputError

EPILOG = """examples:
  kinetosis view                          # live graph, ws://127.0.0.1:8765 (+ 8766 for Lichtblick)
  kinetosis view --host 0.0.0.0           # open to the flight-test network (anyone on it can watch)
  kinetosis view bags/graph_new_seed1_lockstep_60s --loop
  kinetosis view --topics /imu /kinetosis/fmss/nonlinear
"""


def register(subparsers):
    p = subparsers.add_parser(
        "view", help="serve the live graph (or a bag) to Foxglove / Lichtblick over WebSocket",
        description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", nargs="?", metavar="BAG",
                   help="replay this bag (rosbag2 directory, .mcap, ROS 1 .bag) instead of the live graph")
    add_server_arguments(p)
    p.add_argument("--rate", type=float, default=1.0, help="BAG: playback speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="BAG: start again at the end")
    p.add_argument("--no-wait", action="store_true",
                   help="BAG: start playing at once (default: when the first client subscribes, so "
                   "the viewer sees the flight from its start)")
    p.add_argument("--exit-at-end", action="store_true",
                   help="BAG: exit after the last message (default: keep serving until Ctrl-C)")
    p.add_argument("--json", action="store_true",
                   help="on exit, print what was served (messages, clients, dropped frames) as JSON")
    p.set_defaults(func=run)


def add_server_arguments(p):
    """--host/--port/--compat-port/--topics/--backlog, shared with ``kinetosis graph --view``."""
    from kinetosis_ros.io.foxglove_ws import DEFAULT_BACKLOG, DEFAULT_PORT

    p.add_argument("--host", default="127.0.0.1",
                   help="bind address (default 127.0.0.1: this machine only; 0.0.0.0 serves the "
                   "flight-test network, where anyone who reaches the port can watch)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"foxglove.sdk.v1 port, the Foxglove app (default {DEFAULT_PORT})")
    p.add_argument("--compat-port", type=int, default=None,
                   help="foxglove.websocket.v1 port for Lichtblick and @foxglove/ws-protocol "
                   "clients (default PORT+1; -1: none)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC",
                   help="topics to serve (default: every graph topic, or every topic of BAG)")
    p.add_argument("--backlog", type=int, default=DEFAULT_BACKLOG,
                   help=f"messages queued per client before the oldest is dropped "
                   f"(default {DEFAULT_BACKLOG})")


def check_server_arguments(args):
    if not 0 <= args.port <= 65535:
        raise InputError(f"--port {args.port}: not a port number")
    if args.compat_port is not None and not (-1 <= args.compat_port <= 65535):
        raise InputError(f"--compat-port {args.compat_port}: not a port number (-1: none)")
    if args.backlog < 1:
        raise InputError("--backlog must be at least 1")


def run(args):
    check_server_arguments(args)
    if args.bag is None:
        return run_live(args)
    if not args.rate > 0:
        raise InputError(f"--rate must be positive, got {args.rate}")
    return serve_bag(args)


def run_live(args):
    from kinetosis_ros.nodes import foxglove_view

    return foxglove_view.main(foxglove_view.ros_arguments(args))


def start_view(specs, args):
    from kinetosis_ros.io.foxglove_ws import FoxgloveView

    try:
        return FoxgloveView(specs, host=args.host, port=args.port, compat_port=args.compat_port,
                            backlog=args.backlog)
    except OSError as exc:  # port taken, address not available
        raise InputError(f"cannot serve on {args.host}:{args.port}: {exc}") from None
    except RuntimeError as exc:  # the SDK reports bind errors as RuntimeError
        raise InputError(f"cannot serve on {args.host}:{args.port}: {exc}") from None


def announce(view, what):
    print(f"kinetosis view: serving {len(view.topics)} topics of {what} on "
          f"ws://{view.host}:{view.port} (foxglove.sdk.v1, Foxglove)"
          + (f" and ws://{view.host}:{view.compat_port} (foxglove.websocket.v1, Lichtblick)"
             if view.compat_port else "") + "; Ctrl-C stops", file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
def bag_channel_specs(bag, topics):
    from kinetosis_ros.io.foxglove_ws import ChannelSpec, ros2msg_definition

    chosen = topics or sorted(bag.topics)
    missing = [t for t in chosen if t not in bag.topics]
    if missing:
        raise InputError(f"{bag.path}: no topic(s) {', '.join(missing)} "
                         f"(bag has: {', '.join(sorted(bag.topics))})")
    specs = []
    for topic in chosen:
        msgtype = bag.topics[topic].msgtype
        try:
            specs.append(ChannelSpec(topic, msgtype, ros2msg_definition(msgtype)))
        except KeyError:
            print(f"kinetosis view: {topic}: type {msgtype} has no known definition; not served",
                  file=sys.stderr)
    if not specs:
        raise InputError(f"{bag.path}: nothing to serve")
    return specs


def serve_bag(args):
    from kinetosis_ros.io.bags import open_bag

    with open_bag(args.bag) as bag:
        specs = bag_channel_specs(bag, args.topics)
        view = start_view(specs, args)
        try:
            announce(view, args.bag)
            plays = _serve_bag(view, bag, specs, args)
        finally:
            view.close()
            stats = view.stats()
            if line := view.cut_clients_message():
                print(f"kinetosis view: {line}", file=sys.stderr)
    if args.json:
        from kinetosis_ros.cli.output import emit_json

        emit_json({"bag": str(args.bag), "topics": [s.topic for s in specs], "plays": plays,
                   **stats})
    return 0


def _serve_bag(view, bag, specs, args):
    stamped = {s.topic: s.stamped for s in specs}
    if not args.no_wait:
        print("kinetosis view: waiting for a client to subscribe", file=sys.stderr, flush=True)
        while not view.listener.first_subscription.wait(0.2):
            pass
    plays = 0
    while True:
        _play_once(view, bag, list(stamped), stamped, args.rate)
        plays += 1
        if not args.loop:
            break
    if args.exit_at_end:
        return plays
    print(f"kinetosis view: replay finished ({view.published} messages); serving until Ctrl-C",
          file=sys.stderr, flush=True)
    while True:
        time.sleep(1.0)


def _play_once(view, bag, topics, stamped, rate):
    from kinetosis_ros.io.bags import playback_schedule
    from kinetosis_ros.io.cdr import cdr_header_stamp_ns

    start = time.monotonic()
    for due_s, topic, _, data, log_ns in playback_schedule(bag, topics, rate):
        delay = start + due_s - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        stamp = cdr_header_stamp_ns(data) if stamped[topic] else None
        view.publish(topic, data, log_ns if stamp is None else stamp)
