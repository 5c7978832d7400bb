"""Vehicle models: parameters, kinematics, CasADi dynamics, thrusters and output layer."""

from wievle_ocp.models.dynamics import (
    DOF4_IN_DOF6,
    STATE_NAMES_4DOF,
    STATE_NAMES_6DOF,
    dynamics,
    state_derivative,
)
from wievle_ocp.models.output_layer import OutputLayer, ThrustCurve, thrust_curve
from wievle_ocp.models.params import ParameterError, VehicleParams, load_params, preset_names
from wievle_ocp.models.thrusters import ThrusterGeometry, thruster_geometry

__all__ = [
    "DOF4_IN_DOF6",
    "STATE_NAMES_4DOF",
    "STATE_NAMES_6DOF",
    "OutputLayer",
    "ParameterError",
    "ThrustCurve",
    "ThrusterGeometry",
    "VehicleParams",
    "dynamics",
    "load_params",
    "preset_names",
    "state_derivative",
    "thrust_curve",
    "thruster_geometry",
]
