"""``wievle log info LOG [--json FILE] [--sysid N]`` and ``wievle log plot LOG --out DIR``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle log`` on the CLI's subparsers."""
    p = sub.add_parser("log", help="read a vehicle's log (ArduSub .tlog or DataFlash .BIN)")
    what = p.add_subparsers(dest="log_command", required=True)
    info = what.add_parser("info", help="what the log holds: vehicle, firmware, frame, "
                           "messages and rates, skipped frames, parameters, usable stretches")
    info.add_argument("log", help="the .tlog or .BIN file")
    info.add_argument("--json", help="also write the summary to this JSON file")
    info.add_argument("--sysid", type=int, help="the vehicle's MAVLink system id (a tlog "
                      "with several submarines)")
    info.set_defaults(func=_cmd_info)
    plot = what.add_parser("plot", help="depth, attitude, rates, velocity, PWM and thrust as "
                           "PNGs, and timeseries.csv")
    plot.add_argument("log", help="the .tlog or .BIN file")
    plot.add_argument("--out", required=True, help="output folder")
    plot.add_argument("--sysid", type=int, help="the vehicle's MAVLink system id")
    plot.add_argument("--preset", default="physical", help="vehicle preset whose thruster "
                      "curve turns PWM into thrust (default physical: T200 at 16 V)")
    plot.set_defaults(func=_cmd_plot)


def _cmd_info(args: argparse.Namespace) -> int:
    from wievle_ocp.vehicle_logs.info import render, summary
    from wievle_ocp.vehicle_logs.log import read_log

    info = summary(read_log(args.log, args.sysid))
    print(render(info))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(info, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    from wievle_ocp.models.output_layer import thrust_curve
    from wievle_ocp.models.params import load_params
    from wievle_ocp.vehicle_logs.log import read_log
    from wievle_ocp.vehicle_logs.plot import write_plots

    curve = thrust_curve(load_params(args.preset))
    log = read_log(args.log, args.sysid)
    paths = write_plots(log, curve, Path(args.out))
    print(f"wrote {args.out}/ ({', '.join(p.name for p in paths)})")
    return 0
