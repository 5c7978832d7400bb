"""``wievle sitl --ardupilot-json [--port N] [--bind ADDR] [--preset P] [--scenario S]
[--channels C1,C2,C3,C4]`` and ``wievle sitl --listen URL [--scenario S] [--speed K]
[--preset P] [--channels C1,C2,C3,C4]``.

The ``sitl`` command: the WIEVLE model at the simulator end of a link to an autopilot. The
parser module is loaded on every ``wievle`` call, so the plant (CasADi) and the server are
imported only when the command runs.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from wievle_ocp.bridge.vehicle import SitlVehicle


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle sitl`` on the CLI's subparsers."""
    p = sub.add_parser("sitl", help="the WIEVLE model as the vehicle of a simulated link "
                       "(ArduPilot SITL's JSON physics)")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--ardupilot-json", action="store_true", help="be the physics of "
                      "ArduPilot's SITL (sim_vehicle.py -v ArduSub --model JSON:ADDR): "
                      "servo frames in, one JSON state line back per frame (docs/bridge.md)")
    mode.add_argument("--listen", metavar="URL", help="be an ArduSub stand-in on a MAVLink "
                      "link for desk tests of a companion computer (pymavlink URL: "
                      "udpin:0.0.0.0:14550, udpout:HOST:PORT, tcpin:ADDR:PORT); "
                      "docs/bridge.md")
    p.add_argument("--speed", type=float, default=1.0, help="--listen: simulated seconds "
                   "per wall-clock second (default 1, real time)")
    p.add_argument("--port", type=int, default=9002, help="--ardupilot-json: UDP port to "
                   "listen on (default 9002, where SITL sends)")
    p.add_argument("--bind", default="127.0.0.1", help="--ardupilot-json: IPv4 address to listen "
                   "on (default 127.0.0.1; 0.0.0.0 for a SITL on another machine)")
    p.add_argument("--scenario", default="hover", help="built-in scenario name or scenario "
                   "TOML: the initial state a reset returns to, the current, the plant's "
                   "step (default hover: at rest at 5 m)")
    p.add_argument("--preset", help="vehicle preset name or TOML path (default: the "
                   "scenario's)")
    p.add_argument("--channels", default="1,2,3,4", help="output channel of thruster "
                   "1..4, the n of SERVOn_FUNCTION = 33..36 (default 1,2,3,4)")
    p.set_defaults(func=_cmd_sitl)


def _cmd_sitl(args: argparse.Namespace) -> int:
    from wievle_ocp.bridge.vehicle import SitlVehicle, parse_channels
    from wievle_ocp.scenario import load_scenario

    channels = parse_channels(args.channels)
    scenario = load_scenario(args.scenario)
    if args.preset:
        scenario = scenario.with_preset(args.preset)
    params = scenario.vehicle_params()
    vehicle = SitlVehicle(params, scenario.initial_state, scenario.current,
                          1.0 / scenario.plant_hz, channels)
    if args.listen:
        return _listen(args, vehicle, scenario.name)
    from wievle_ocp.bridge.ardupilot_json import JsonPhysicsServer

    server = JsonPhysicsServer(vehicle, args.bind, args.port,
                               log=lambda line: print(f"wievle sitl: {line}", flush=True))
    host, port = server.address
    print(f"wievle sitl: ArduPilot JSON physics of {params.name} ({scenario.name}) on "
          f"{host}:{port}, thrusters 1..4 on outputs {', '.join(map(str, channels))}; "
          "waiting for SITL's frames (Ctrl-C stops)", flush=True)
    try:
        server.serve()
    except KeyboardInterrupt:
        pass  # Ctrl-C is how the user ends it; serve() has closed the socket
    print(f"wievle sitl: stopped at t = {vehicle.time_s:.3f} s: {server.stats.summary()}",
          flush=True)
    return 0


def _listen(args: argparse.Namespace, vehicle: SitlVehicle, scenario_name: str) -> int:
    from wievle_ocp.bridge.autopilot_standin import AutopilotStandin
    from wievle_ocp.bridge.mavlink_endpoint import MavlinkEndpoint

    endpoint = MavlinkEndpoint(AutopilotStandin(vehicle), args.listen, args.speed,
                               log=lambda line: print(f"wievle sitl: {line}", flush=True))
    print(f"wievle sitl: ArduSub stand-in (MANUAL mode, not ArduSub) of "
          f"{vehicle.params.name} ({scenario_name}) on {args.listen} at "
          f"{args.speed:g}x real time, disarmed (Ctrl-C stops)", flush=True)
    try:
        endpoint.serve()
    except KeyboardInterrupt:
        pass  # Ctrl-C is how the user ends it; serve() has closed the link
    print(f"wievle sitl: stopped: {endpoint.summary()}", flush=True)
    return 0
