"""``kinetosis import ulog|dataflash LOG OUT_BAG``: flight logs -> rosbag2 MCAP with sensor_msgs/Imu.

Frames FRD/NED -> FLU/ENU as documented in :mod:`kinetosis_ros.io.importers` and docs/data.md.
"""
from __future__ import annotations

import sys


def register(subparsers):
    p = subparsers.add_parser(
        "import", epilog="example: kinetosis import ulog flight.ulg flight_bag",
        help="convert PX4 ULog / ArduPilot DataFlash logs to a rosbag2 MCAP IMU bag",
        description="Convert a flight log into a rosbag2 MCAP bag with sensor_msgs/Imu in ROS "
        "frames (FLU body, ENU world; REP-103/145), ready for `kinetosis score`.")
    sub = p.add_subparsers(dest="log_format", metavar="FORMAT",
                           help="the log's format (kinetosis import FORMAT --help)")
    for name, helptext in (("ulog", "PX4 ULog (.ulg) via pyulog"),
                           ("dataflash", "ArduPilot DataFlash (.bin) via pymavlink")):
        q = sub.add_parser(name, help=helptext, description=helptext,
                           epilog=f"example: kinetosis import {name} flight.{ {'ulog': 'ulg', 'dataflash': 'bin'}[name]} flight_bag")
        q.add_argument("log", metavar="LOG", help="input log file")
        q.add_argument("out", metavar="OUT_BAG", help="output rosbag2 directory (must not exist)")
        q.add_argument("--topic", default="/imu", help="Imu topic name (default /imu)")
        q.add_argument("--frame-id", default="base_link", help="header.frame_id (default base_link)")
        q.add_argument("--start-ns", type=int, default=0,
                       help="added to the log's time since boot to make the stamps (ns)")
        if name == "dataflash":
            q.add_argument("--imu-instance", type=int, default=0, help="IMU instance (default 0)")
        q.add_argument("--json", action="store_true", help="print only JSON on stdout")
        q.set_defaults(func=run)
    p.set_defaults(func=lambda args: (p.print_help(sys.stderr), 2)[1])


def run(args):
    from kinetosis_ros.io import importers

    if args.log_format == "ulog":
        log = importers.read_ulog(args.log)
    else:
        log = importers.read_dataflash(args.log, imu_instance=args.imu_instance)
    summary = importers.write_imu_bag(args.out, log, topic=args.topic, frame_id=args.frame_id,
                                      start_ns=args.start_ns)
    summary["log"] = str(args.log)
    from kinetosis_ros.cli.output import wrote

    wrote(args.out, summary)
    if args.json:
        from kinetosis_ros.cli.output import emit_json

        emit_json(summary)
    else:
        print(f"{args.log} -> {args.out}: {summary['samples']} sensor_msgs/Imu on "
              f"{summary['topic']}, {summary['duration_s']:.2f} s at {summary['rate_hz']:.1f} Hz "
              f"(sources: {', '.join(f'{k}={v}' for k, v in summary['sources'].items())})")
    return 0
