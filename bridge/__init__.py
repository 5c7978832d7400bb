"""The WIEVLE model at the other end of a link to an autopilot.

``wievle sitl --ardupilot-json`` (:mod:`wievle_ocp.bridge.ardupilot_json`): the plant as the
physics of ArduPilot's SITL through its JSON backend, so that ArduSub's own firmware flies
the WIEVLE model. The wire format is :mod:`wievle_ocp.bridge.json_protocol`, the vehicle
stepped from pulse widths :mod:`wievle_ocp.bridge.vehicle`, the command
:mod:`wievle_ocp.bridge.command`.

``wievle sitl --listen URL``: an ArduSub stand-in (not ArduSub) on a MAVLink link for desk
tests of a companion computer; the autopilot's side, without sockets,
:mod:`wievle_ocp.bridge.autopilot_standin`, the link and the real-time loop
:mod:`wievle_ocp.bridge.mavlink_endpoint`. docs/bridge.md.
"""
