"""The WIEVLE model at the other end of a link to an autopilot.

``wievle sitl --ardupilot-json`` (:mod:`wievle_ocp.bridge.ardupilot_json`): the plant as the
physics of ArduPilot's SITL through its JSON backend, so that ArduSub's own firmware flies
the WIEVLE model. The wire format is :mod:`wievle_ocp.bridge.json_protocol`, the vehicle
stepped from pulse widths :mod:`wievle_ocp.bridge.vehicle`, the command
:mod:`wievle_ocp.bridge.command`. docs/bridge.md.
"""
