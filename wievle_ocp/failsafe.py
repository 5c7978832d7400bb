"""Vehicle failsafes in the harness: the navigation failsafe and the seabed guard.

**Navigation failsafe** (as ArduSub's EKF failsafe, which switches to depth hold when the
EKF's variances pass ``FS_EKF_THRESH``, and its sensor failsafe, which gives up automatic
depth control when the depth sensor is lost). Fed the estimator's health every control
step (:class:`NavHealth`), :class:`NavigationFailsafe` trips when

- ``sigma_xy``: the horizontal position sigma sqrt(P_xx + P_yy) exceeds ``sigma_xy_m``;
- ``sigma_z``: the depth sigma exceeds ``sigma_z_m``;
- ``divergence``: the filter reported a divergence (a run of innovation-gate rejections it
  recovered from by inflating P, or a non-finite update), when ``on_divergence``;
- ``sensor_lost``: a sensor of ``sensors`` went stale or froze
  (:class:`wievle_ocp.estimation.sensor_faults.SensorMonitor`).

Once tripped it stays tripped (a pilot, not the vehicle, decides that the navigation is
good again) and, instead of the controller, flies its behaviour:

- ``hold``: depth and heading of the estimate at the trip instant, zero surge and sway
  demand (:class:`HoldLaw`);
- ``surface``: ascend at ``SURFACE_SPEED_M_S`` holding the heading, zero horizontal demand,
  and neutral (zero) thrust once the estimate is at the surface;
- ``off``: events are logged, the controller keeps flying.

Every reason is logged once, with its time (``failsafe_events``). Scenario table::

    [failsafe]                  # every key optional; on by default with an EKF estimator
    behaviour = "hold"          # "hold" | "surface" | "off"
    sigma_xy_m = 3.0            # horizontal position sigma that trips it [m]
    sigma_z_m = 0.5             # depth sigma that trips it [m]
    on_divergence = true
    sensors = ["depth"]         # sensors whose loss trips it

The default ``sigma_xy_m`` = 3 m: with the GPS fix of the start (1 m per axis) a DVL-aided
`mems` filter sits at 1.42 m for minutes (measured on a 60 s pose hold); without the DVL it
passes 3 m after about 6 s. The thesis scenarios the control study draws its targets from
(``pose-fig34/35/36``, ``translate-30m``, ``mpc-corridor``) set ``behaviour = "off"``: the
study compares controllers flying on the estimate, which a failsafe would replace.

**Seabed guard.** With a finite ``[constraints] depth`` maximum (the seabed for the centre)
:class:`BottomGuard` caps the commanded heave force so that the vehicle, as the controller
sees it, stops ``BOTTOM_MARGIN_M`` above it: the cap is a critically damped spring-damper
towards that depth (natural frequency ``BOTTOM_OMEGA``), applied only when the command
pushes harder down than it, and the capped wrench is re-allocated (surge, sway and yaw kept
when the thrusters can give them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wievle_ocp.estimation.sensors import AIDING_SENSORS
from wievle_ocp.models.allocation import ConstrainedAllocator
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.models.trim import trim
from wievle_ocp.models.validation import Fields, InputError
from wievle_ocp.results import SimResult

BEHAVIOURS = ("hold", "surface", "off")
# Hold law: critically damped second order on depth and heading (zeta = 1). 0.5 rad/s puts
# the time constant (2 s) well above the thrust lag and the 10 Hz MPC period, and asks
# m_z omega^2 = 5 N per metre of depth error of the thesis vehicle (M_zz ~ 20 kg): a gentle
# demand next to the ~40 N per thruster of its trim.
HOLD_OMEGA = 0.5
# ASSUMED: a slow ascent (ArduSub's default pilot climb rate is 0.5 m/s; half of it, since
# nothing overhead is known).
SURFACE_SPEED_M_S = 0.25
BOTTOM_MARGIN_M = 0.1
BOTTOM_OMEGA = 1.0
TRIM_DEPTH_M = 5.0


class FailsafeError(InputError):
    """A ``[failsafe]`` table is invalid; the message names the field."""


@dataclass(frozen=True)
class FailsafeConfig:
    """A validated ``[failsafe]`` table (module docstring).

    Raises
    ------
    FailsafeError
        On an unknown behaviour, a sensor that is not an aiding sensor or a bad threshold.
    """

    behaviour: str = "hold"
    sigma_xy_m: float = 3.0
    sigma_z_m: float = 0.5
    on_divergence: bool = True
    sensors: tuple[str, ...] = ("depth",)

    def __post_init__(self) -> None:
        check = Fields(error=FailsafeError)
        check.choice(self.behaviour, BEHAVIOURS, "behaviour")
        check.number(self.sigma_xy_m, "sigma_xy_m", positive=True, finite=False, unit="m")
        check.number(self.sigma_z_m, "sigma_z_m", positive=True, finite=False, unit="m")
        if not isinstance(self.on_divergence, bool):
            raise check.fail("on_divergence", f"expected true or false, got "
                             f"{self.on_divergence!r}")
        if not isinstance(self.sensors, tuple | list):
            raise check.fail("sensors", f"expected a list of sensor names, got "
                             f"{self.sensors!r}")
        for i, name in enumerate(self.sensors):
            check.choice(name, AIDING_SENSORS, f"sensors[{i}]")

    @property
    def active(self) -> bool:
        """Whether a trip changes what the vehicle does."""
        return self.behaviour != "off"


def failsafe_config(raw: Mapping[str, Any] | None, where: str = "failsafe") -> FailsafeConfig:
    """Validate a scenario's ``[failsafe]`` table (None: the defaults).

    Raises
    ------
    FailsafeError
        Naming the field, e.g. ``failsafe.behavior: unknown key; did you mean 'behaviour'?``.
    """
    if raw is None:
        return FailsafeConfig()
    check = Fields(error=FailsafeError)
    check.table(raw, where, [f for f in FailsafeConfig.__dataclass_fields__])
    values = dict(raw)
    if isinstance(values.get("sensors"), list):
        values["sensors"] = tuple(values["sensors"])
    try:
        return FailsafeConfig(**values)
    except FailsafeError as exc:
        raise FailsafeError(f"{where}.{exc}") from None


@dataclass(frozen=True)
class NavHealth:
    """What the estimator tells the failsafe at a control step.

    Attributes
    ----------
    sigma_xy_m : float
        sqrt(P_xx + P_yy) [m].
    sigma_z_m : float
        sqrt(P_zz) [m].
    divergence : tuple of str
        Sensors (or "update") of the divergence events since the last call.
    lost : tuple of str
        Sensors currently stale or frozen.
    """

    sigma_xy_m: float
    sigma_z_m: float
    divergence: tuple[str, ...] = ()
    lost: tuple[str, ...] = ()


@dataclass(frozen=True)
class FailsafeEvent:
    """A failsafe reason seen for the first time.

    Attributes
    ----------
    t : float
        Time [s].
    reason : str
        "divergence", "sensor_lost", "sigma_xy", "sigma_z", or "seabed" (the seabed
        guard capped the heave demand).
    detail : str
        E.g. "3.002 m > 3 m" (sigma_xy), "compass" (divergence), "depth" (sensor_lost).
    action : str
        What the vehicle did: the behaviour, "none" (``off``, or already tripped) or
        "heave capped".
    """

    t: float
    reason: str
    detail: str
    action: str


class HoldLaw:
    """Depth (or ascent) and heading hold with zero surge and sway demand.

    Heave force Z = Z_0 + M_zz (omega^2 (z_hold - z) - 2 omega w) (or, ascending,
    Z_0 + M_zz 2 omega (-SURFACE_SPEED_M_S - w)) and yaw moment
    N = M_psipsi (omega^2 wrap(psi_hold - psi) - 2 omega r), a critically damped second
    order on the rigid-body plus added mass (Fossen 2021 §12.2 PD with acceleration
    feedforward left out), Z_0 the heave force of the hover trim; the wrench [0, 0, Z, N] is
    allocated in [T_REV, T_FWD] x health
    (:class:`wievle_ocp.models.allocation.ConstrainedAllocator`,
    heave weighted first).

    Parameters
    ----------
    params : VehicleParams
        The controller's model of the vehicle.
    """

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self.B4 = thruster_geometry(params).B4
        self.trim_thrust = trim(params, TRIM_DEPTH_M).thrust
        self.z0 = float(self.B4[2] @ self.trim_thrust)
        self.m_z, self.i_z = float(params.M[2, 2]), float(params.M[5, 5])
        t = params.thrusters
        self.allocator = ConstrainedAllocator(self.B4, np.full(4, t.t_rev_n),
                                              np.full(4, t.t_fwd_n),
                                              preferred_thrust=self.trim_thrust)

    def set_health(self, health: np.ndarray) -> None:
        """The thrust box [T_REV, T_FWD] x health of the thrusters the controller knows of."""
        t = self.params.thrusters
        self.allocator.set_limits(t.t_rev_n * np.asarray(health), t.t_fwd_n * np.asarray(health))

    def heave(self, x_hat: np.ndarray, z_hold: float | None) -> float:
        """Heave force [N] holding depth z_hold [m] (None: ascending)."""
        w, omega = float(x_hat[8]), HOLD_OMEGA
        if z_hold is None:
            return self.z0 + self.m_z * 2.0 * omega * (-SURFACE_SPEED_M_S - w)
        return self.z0 + self.m_z * (omega**2 * (z_hold - float(x_hat[2])) - 2.0 * omega * w)

    def command(self, x_hat: np.ndarray, z_hold: float | None, psi_hold: float) -> np.ndarray:
        """Thrusts [N] (4,): hold z_hold (None: ascend; zero thrust once the estimate is
        within a hull radius of the surface) and psi_hold [rad]."""
        if z_hold is None and x_hat[2] < self.params.hull.radius_m:
            return np.zeros(4)
        e_psi = math.atan2(math.sin(psi_hold - x_hat[5]), math.cos(psi_hold - x_hat[5]))
        n = self.i_z * (HOLD_OMEGA**2 * e_psi - 2.0 * HOLD_OMEGA * float(x_hat[11]))
        return self.allocator.allocate([0.0, 0.0, self.heave(x_hat, z_hold), n]).thrust


class NavigationFailsafe:
    """The navigation failsafe of one run (module docstring).

    Parameters
    ----------
    config : FailsafeConfig
    law : HoldLaw
        Flies the behaviour once tripped.

    Attributes
    ----------
    tripped_at : float or None
        Time of the first trip [s].
    events : list of FailsafeEvent
    """

    def __init__(self, config: FailsafeConfig, law: HoldLaw) -> None:
        self.config, self.law = config, law
        self.tripped_at: float | None = None
        self.events: list[FailsafeEvent] = []
        self._seen: set[str] = set()
        self._hold: tuple[float | None, float] = (None, 0.0)

    def _reasons(self, health: NavHealth) -> list[tuple[str, str]]:
        c = self.config
        out = []
        if c.on_divergence and health.divergence:
            out.append(("divergence", ", ".join(health.divergence)))
        lost = [name for name in health.lost if name in c.sensors]
        if lost:
            out.append(("sensor_lost", ", ".join(lost)))
        if health.sigma_xy_m > c.sigma_xy_m:
            out.append(("sigma_xy", f"{health.sigma_xy_m:.4g} m > {c.sigma_xy_m:g} m"))
        if health.sigma_z_m > c.sigma_z_m:
            out.append(("sigma_z", f"{health.sigma_z_m:.4g} m > {c.sigma_z_m:g} m"))
        return out

    def check(self, t: float, health: NavHealth, x_hat: np.ndarray) -> bool:
        """Log the new reasons at time t [s]; True when the behaviour flies the vehicle."""
        for reason, detail in self._reasons(health):
            if reason in self._seen:
                continue
            self._seen.add(reason)
            first = self.tripped_at is None
            self.events.append(FailsafeEvent(t, reason, detail,
                                             self.config.behaviour if first and
                                             self.config.active else "none"))
            if first:
                self.tripped_at = t
                z = None if self.config.behaviour == "surface" else float(x_hat[2])
                self._hold = (z, float(x_hat[5]))
        return self.tripped_at is not None and self.config.active

    def command(self, x_hat: np.ndarray) -> np.ndarray:
        """The behaviour's thrusts [N] (4,)."""
        return self.law.command(x_hat, *self._hold)


class BottomGuard:
    """Caps the heave demand so that the vehicle stops above the seabed (module docstring).

    Parameters
    ----------
    law : HoldLaw
        Its model, trim and allocator.
    depth_max_m : float
        Deepest allowed depth of the centre [m].
    """

    def __init__(self, law: HoldLaw, depth_max_m: float) -> None:
        self.law = law
        self.z_limit = depth_max_m - BOTTOM_MARGIN_M
        self.steps = 0
        self.first_t: float | None = None

    def limit(self, t: float, x_hat: np.ndarray, cmd: np.ndarray) -> np.ndarray:
        """The command [N] (4,) with its heave force capped, if it had to be."""
        law = self.law
        w, omega = float(x_hat[8]), BOTTOM_OMEGA
        cap = law.z0 + law.m_z * (omega**2 * (self.z_limit - float(x_hat[2]))
                                  - 2.0 * omega * w)
        tau = law.B4 @ cmd
        if tau[2] <= cap:
            return cmd
        self.steps += 1
        if self.first_t is None:
            self.first_t = t
        tau[2] = cap
        return law.allocator.allocate(tau).thrust


@dataclass(frozen=True, kw_only=True)
class SafetyResult(SimResult):
    """A run with a navigation failsafe or a seabed guard.

    Attributes
    ----------
    failsafe : dict
        The ``[failsafe]`` settings ({} without an estimator).
    failsafe_events : tuple of dict
        :class:`FailsafeEvent` as dicts (t, reason, detail, action), in time order.
    seabed_guard_steps : int
        Control steps whose heave demand the seabed guard capped.
    """

    failsafe: dict[str, Any] = field(default_factory=dict)
    failsafe_events: tuple[dict[str, Any], ...] = ()
    seabed_guard_steps: int = 0
