"""wievle-ocp core: scenarios, the closed-loop harness, metrics, results and the CLI."""

from wievle_ocp.metrics import compute_metrics
from wievle_ocp.provenance import installed_version
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import Scenario, ScenarioError, load_scenario, scenario_names
from wievle_ocp.simulate import SimulationError, simulate

__version__ = installed_version()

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
