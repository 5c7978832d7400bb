"""wievle-ocp core: scenarios, the closed-loop harness, metrics, results and the CLI."""

import importlib.metadata

try:
    __version__ = importlib.metadata.version("wievle-ocp")
except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

from wievle_ocp.metrics import compute_metrics
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import Scenario, ScenarioError, load_scenario, scenario_names
from wievle_ocp.simulate import SimulationError, simulate

__all__ = [
    "__version__",
    "Scenario",
    "ScenarioError",
    "SimResult",
    "SimulationError",
    "compute_metrics",
    "load_scenario",
    "scenario_names",
    "simulate",
]
