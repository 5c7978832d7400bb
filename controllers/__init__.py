"""Controllers, selected by name: all speak ``step(t, x_hat, reference) -> T_cmd [N]``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from wievle_ocp.controllers.base import Controller, HealthAware, OverrunAware, StatusReporting
from wievle_ocp.controllers.cascade import (
    PIDCascade,
    ThesisCascade,
    load_pid_gains,
    load_thesis_gains,
)
from wievle_ocp.controllers.linear_mpc import LinearMPC
from wievle_ocp.controllers.lqr import LQRController
from wievle_ocp.controllers.mpc_config import load_mpc_config
from wievle_ocp.controllers.nmpc import NonlinearMPC, nmpc_variant
from wievle_ocp.controllers.open_loop import OpenLoopThrust
from wievle_ocp.models.environment import Environment
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.validation import Fields, InputError


@dataclass(frozen=True)
class TuningFiles:
    """Where a controller's tuning comes from: preset names or TOML paths; None: the
    files of the model's preset (``controllers/mpc/<name>.toml``, ``controllers/gains/``).

    Attributes
    ----------
    mpc : str or None
        MPC/LQR settings (:func:`wievle_ocp.controllers.mpc_config.load_mpc_config`).
    gains : str or None
        PID gains (:func:`wievle_ocp.controllers.cascade.load_pid_gains`).
    """

    mpc: str | None = None
    gains: str | None = None


Factory = Callable[[VehicleParams, float, str, Environment, TuningFiles], Controller]


def _nmpc(real_time: bool, dof: int | None = None) -> Factory:
    return lambda params, dt, kind, env, files: nmpc_variant(params, env, real_time, dof,
                                                             files.mpc)


# name -> (reference kinds it accepts, factory(params, dt, reference_kind, environment,
# tuning files)). The PID cascades and the open-loop schedule run at the scenario's rate;
# the MPCs at the prediction step of their settings (controllers/mpc/<preset>.toml).
_REGISTRY: dict[str, tuple[tuple[str, ...], Factory]] = {
    "open-loop": (("thrust",), lambda params, dt, kind, env, files: OpenLoopThrust(dt)),
    "pid": (("pose", "velocity"), lambda params, dt, kind, env, files: PIDCascade(
        params, dt, kind, *load_pid_gains(files.gains or params.name))),
    "pid-thesis": (("pose", "velocity"), lambda params, dt, kind, env, files: ThesisCascade(
        params, dt, kind, load_thesis_gains(files.gains or params.name))),
    "nmpc": (("pose",), _nmpc(False)),
    "nmpc-rt": (("pose",), _nmpc(True)),
    "nmpc-6dof": (("pose",), _nmpc(False, 6)),
    "nmpc-6dof-rt": (("pose",), _nmpc(True, 6)),
    "mpc-linear": (("pose",), lambda params, dt, kind, env, files: LinearMPC(
        params, load_mpc_config(files.mpc or params.name), env)),
    "lqr": (("pose",), lambda params, dt, kind, env, files: LQRController(
        params, dt, load_mpc_config(files.mpc or params.name))),
}


class ControllerChoiceError(InputError):
    """An unknown controller name, or one that cannot follow the reference kind."""


def controller_names() -> list[str]:
    """Names accepted by :func:`make_controller`."""
    return sorted(_REGISTRY)


def make_controller(name: str, params: VehicleParams, reference_kind: str, dt: float,
                    environment: Environment | None = None,
                    tuning: TuningFiles | None = None) -> Controller:
    """Build the controller ``name`` for a vehicle and a reference kind, tuned from
    ``tuning`` (default: the files of ``params.name``).

    Raises
    ------
    ControllerChoiceError
        Unknown name (with a "did you mean"), or a controller that cannot follow this kind
        of reference.
    InputError
        A tuning file that does not load.
    """
    check = Fields(error=ControllerChoiceError)
    kinds, factory = _REGISTRY[check.choice(name, _REGISTRY, "controller")]
    if reference_kind not in kinds:
        raise check.fail("controller", f"{name!r} follows {list(kinds)} references, not "
                         f"{reference_kind!r}")
    return factory(params, dt, reference_kind, environment or Environment(),
                   tuning or TuningFiles())


__all__ = ["Controller", "HealthAware", "LQRController", "LinearMPC", "NonlinearMPC",
           "OpenLoopThrust", "OverrunAware", "PIDCascade", "StatusReporting", "ThesisCascade",
           "TuningFiles", "controller_names", "make_controller"]
