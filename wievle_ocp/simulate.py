"""The closed-loop harness: one simulation loop for every controller.

Every part runs at its own rate on one clock of plant steps (``docs/design.md``)::

    plant      RK4 sub-steps of 1 / plant_hz, one CasADi call per tick
    estimator  sensors + EKF at the estimator's imu_hz (when the controller sees an estimate)
    controller step(t, x_hat, r) -> T_cmd [N] at 1 / controller.dt
    compute    the command of t_k reaches the output layer at t_k + delay (wievle_ocp.compute)
    output     clip, ESC PWM, thruster curve, health -> T_target; then the thrust lag

A tick is the largest divisor of the controller and the IMU periods of at most
``MAX_TICK_STEPS`` plant steps, so each controller call and each IMU sample falls on a tick
boundary and the plant Function stays small enough to compile in about a second; a delayed
command switches the thrust target inside a tick at its own plant step
(:mod:`wievle_ocp.plant`). The logs are sampled at the controller's instants.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields

import numpy as np

from wievle_ocp.compute import ComputeError, DelayClock
from wievle_ocp.controllers import (
    Controller,
    HealthAware,
    OverrunAware,
    StatusReporting,
    TuningFiles,
    make_controller,
)
from wievle_ocp.estimation.config import estimator_config
from wievle_ocp.estimator import NavSimResult, estimator_for
from wievle_ocp.failsafe import (
    BottomGuard,
    FailsafeEvent,
    HoldLaw,
    NavigationFailsafe,
    SafetyResult,
)
from wievle_ocp.models.output_layer import OutputLayer
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim
from wievle_ocp.plant import PlantStepper, is_preset
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import Scenario, ScenarioError, whole_plant_steps

MAX_TICK_STEPS = 10
# Controller health: why a command was replaced by the safe command (metrics.json
# invalid_command_reasons) and the tolerance of the thrust box [N]; the safe command holds
# the hover trim (wievle_ocp.models.trim.HOVER_DEPTH_M: any depth with the hull submerged gives it).
INVALID_REASONS = ("estimate_not_finite", "command_not_finite", "command_out_of_bounds")
BOX_TOL_N = 1e-9


class SimulationError(RuntimeError):
    """The plant state became non-finite, or a controller broke its contract."""


@dataclass(frozen=True)
class Schedule:
    """The harness clock: every period as a whole number of plant steps.

    Attributes
    ----------
    plant_dt : float
        Plant RK4 step [s].
    tick_steps : int
        Plant steps per tick (one plant call).
    control_ticks : int
        Ticks per controller call.
    imu_ticks : int
        Ticks per IMU sample (0: no estimator).
    n_control : int
        Controller calls in the run.
    """

    plant_dt: float
    tick_steps: int
    control_ticks: int
    imu_ticks: int
    n_control: int

    @property
    def tick_s(self) -> float:
        """Tick length [s]."""
        return self.tick_steps * self.plant_dt


def _whole_steps(period_s: float, plant_dt: float, what: str) -> int:
    steps = whole_plant_steps(period_s, plant_dt)
    if steps is None:
        raise ScenarioError(f"rates: {what} period {period_s * 1e3:.6g} ms is not a whole "
                            f"number of plant steps of {plant_dt * 1e3:.6g} ms")
    return steps


def make_schedule(plant_hz: float, controller_dt: float, imu_dt: float | None,
                  duration_s: float) -> Schedule:
    """The schedule of a run.

    Raises
    ------
    ScenarioError
        A controller or IMU period that is not a whole number of plant steps.
    """
    plant_dt = 1.0 / plant_hz
    control_steps = _whole_steps(controller_dt, plant_dt, "controller")
    common = control_steps
    imu_steps = 0
    if imu_dt is not None:
        imu_steps = _whole_steps(imu_dt, plant_dt, "IMU (estimator.imu_hz)")
        common = math.gcd(control_steps, imu_steps)
    tick = max(d for d in range(1, min(common, MAX_TICK_STEPS) + 1) if common % d == 0)
    return Schedule(plant_dt, tick, control_steps // tick,
                    imu_steps // tick if imu_steps else 0,
                    int(round(duration_s / controller_dt)))


def simulate(
    scenario: Scenario,
    controller: Controller | str | None = None,
    params: VehicleParams | None = None,
    jit: bool | None = None,
    estimator: str | None = None,
    controller_params: VehicleParams | None = None,
) -> SimResult:
    """Run a scenario in closed loop.

    Parameters
    ----------
    scenario : Scenario
        From :func:`wievle_ocp.scenario.load_scenario`.
    controller : Controller or str, optional
        A controller object, or a registry name; default: the scenario's ``controller``.
    params : VehicleParams, optional
        The plant instead of the scenario's (e.g. for parameter sweeps).
    jit : bool, optional
        Compile the plant to C (see :func:`wievle_ocp.plant.plant_step_function`); default:
        when the plant is a built-in preset as shipped (compiled once per machine and
        cached), not for a plant with overrides (a compile would cost more than the run).
    estimator : {"truth", "ekf"}, optional
        Override the scenario's ``estimator`` kind. With "ekf" the controller sees the
        estimate of the INS/EKF (:mod:`wievle_ocp.estimator`), not the plant state.
    controller_params : VehicleParams, optional
        The model a named controller is built with; default: the scenario's ``[controller]``
        model, else the plant.

    Returns
    -------
    SimResult
        A :class:`wievle_ocp.estimator.NavSimResult` when an estimator ran, else a
        :class:`wievle_ocp.failsafe.SafetyResult` when the scenario has a seabed (a finite
        ``[constraints] depth`` maximum), else a plain SimResult.

    Raises
    ------
    SimulationError
        If the state becomes NaN or infinite, or a controller returns no (4,) command.
    ScenarioError
        Rates that do not divide into plant steps, a budget longer than the period.
    """
    plant_params = params or scenario.vehicle_params()
    if controller_params is None:
        controller_params = scenario.controller_params() if scenario.mismatched \
            else plant_params
    if controller is None or isinstance(controller, str):
        controller = make_controller(controller or scenario.controller, controller_params,
                                     scenario.reference_kind, 1.0 / scenario.controller_hz,
                                     scenario.environment,
                                     TuningFiles(scenario.controller_mpc,
                                                 scenario.controller_gains))
    config = estimator_config(scenario.extra.get("estimator"))
    if estimator is not None:
        config = estimator_config({**asdict(config), "kind": estimator})
    nav = estimator_for(config, plant_params, scenario.duration, scenario.initial_state,
                        scenario.sensor_faults)
    sched = make_schedule(scenario.plant_hz, controller.dt, None if nav is None else nav.dt,
                          scenario.duration)
    if jit is None:
        jit = is_preset(plant_params)
    # named thrust levels ("hover", ...) are what the operator believes: the controller model
    loop = _Loop(scenario, controller, plant_params, sched, jit, nav,
                 scenario.reference_table(controller_params), controller_params)
    loop.run()
    return loop.result(controller_params.name if scenario.mismatched
                       or controller_params is not plant_params else "")


class _Loop:
    """The state of one run: plant, output layer, pending command, logs."""

    def __init__(self, scenario: Scenario, controller: Controller, params: VehicleParams,
                 sched: Schedule, jit: bool, nav: object,
                 reference: tuple[np.ndarray, np.ndarray],
                 controller_params: VehicleParams) -> None:
        self.scenario, self.controller, self.params, self.sched = (scenario, controller,
                                                                   params, sched)
        self.nav = nav
        self.plant = PlantStepper(params, sched.tick_s, sched.tick_steps, jit)
        self.output = OutputLayer(params)
        self.clock = DelayClock(scenario.compute)
        try:
            self.budget_s = scenario.compute.budget_s(controller.dt)
        except ComputeError as exc:
            raise ScenarioError(f"{scenario.source}: {exc} of {controller.name!r}") from None
        n = sched.n_control
        self.t = np.arange(n + 1) * controller.dt
        ref_times, ref_values = reference
        self.ref_log = ref_values[np.searchsorted(ref_times, self.t, side="right") - 1]
        self.x_log = np.empty((n + 1, 12))
        self.x_hat_log = np.empty((n + 1, 12)) if nav is not None else None
        self.cmd_log = np.zeros((n + 1, 4))
        self.pwm_log = np.zeros((n + 1, 4))
        self.act_log = np.zeros((n + 1, 4))
        self.ctrl_s = np.zeros(n)
        self.delay_s = np.zeros(n)
        self.overrun = np.zeros(n, dtype=bool)
        # capabilities asked once: a Protocol isinstance check costs ~30 us
        self.reports_status = isinstance(controller, StatusReporting)
        self.overrun_aware = isinstance(controller, OverrunAware)
        self.health_aware = isinstance(controller, HealthAware)
        self.status_log = np.full(n if self.reports_status else 0, "", dtype="<U24")
        self.invalid = 0
        self.invalid_reasons = dict.fromkeys(INVALID_REASONS, 0)
        self.controller_params = controller_params
        self._hover: np.ndarray | None = None   # the safe command's trim, found when needed
        # vehicle failsafes (wievle_ocp.failsafe): navigation with an estimator, seabed guard
        seabed = scenario.environment.depth_max_m
        self.law = (HoldLaw(controller_params) if nav is not None or math.isfinite(seabed)
                    else None)
        self.failsafe = (NavigationFailsafe(scenario.failsafe, self.law) if nav is not None
                         else None)
        self.guard = BottomGuard(self.law, seabed) if math.isfinite(seabed) else None
        self._set_health_box(np.ones(4))

    def run(self) -> None:
        sc, ctrl, plant, sched, nav = (self.scenario, self.controller, self.plant,
                                       self.sched, self.nav)
        instant = self.params.thrusters.lag_s == 0.0
        faults = sorted(sc.faults, key=lambda f: f.at)
        next_fault = 0
        plant.x[:] = sc.initial_state
        plant.current[:] = sc.current
        x = plant.x
        ctrl.reset(x.copy() if nav is None else nav.x_hat())
        m, tick_s = sched.tick_steps, sched.tick_s
        in_effect = np.zeros(4)            # command the output layer is driven with
        target = self.output.apply(in_effect)
        pending: tuple[int, np.ndarray] | None = None  # (plant step it acts at, command)
        health_aware = self.health_aware
        n_ticks = sched.n_control * sched.control_ticks
        loaded = (None, None)   # the targets in the plant's T_old / T_new buffers
        for j in range(n_ticks):
            t = j * tick_s
            step0 = j * m
            control = j % sched.control_ticks == 0
            if next_fault < len(faults) and faults[next_fault].at <= t + 1e-9:
                while next_fault < len(faults) and faults[next_fault].at <= t + 1e-9:
                    fault = faults[next_fault]
                    self.output.set_health(fault.index, fault.health)
                    if fault.known and health_aware:
                        ctrl.set_health(self.output.health.copy())
                        self._set_health_box(self.output.health)
                    next_fault += 1
                target = self.output.apply(in_effect)
            if control:
                # a NaN would have spread over the whole state by now: check once a period
                if not np.isfinite(x).all():
                    raise SimulationError(f"state became non-finite between t = "
                                          f"{t - sched.control_ticks * tick_s:.3f} s and "
                                          f"{t:.3f} s: {x}")
                k = j // sched.control_ticks
                pending = (step0 + self._control_step(k, t), self._last_cmd)
            if pending is not None and pending[0] <= step0:
                in_effect, pending = pending[1], None
                target = self.output.apply(in_effect)
            if control:
                self.pwm_log[k] = target.pwm_us
                self.act_log[k] = target.thrust_target_n if instant else plant.thrust_act
            before = target
            if pending is not None and pending[0] < step0 + m:
                plant.switch[0] = pending[0] - step0
                in_effect, pending = pending[1], None
                target = self.output.apply(in_effect)
            elif plant.switch[0] != 0.0:
                plant.switch[0] = 0.0
            if loaded[0] is not before:
                plant.thrust_old[:] = before.thrust_target_n
            if loaded[1] is not target:
                plant.thrust_new[:] = target.thrust_target_n
            loaded = (before, target)
            plant.step()
            if nav is not None and (j + 1) % sched.imu_ticks == 0:
                nav.sample((j + 1) * tick_s, x)
        if not np.isfinite(x).all():
            raise SimulationError(f"state became non-finite before t = {n_ticks * tick_s:.3f} "
                                  f"s: {x}")
        n = sched.n_control
        self.x_log[n] = x
        if self.x_hat_log is not None:
            self.x_hat_log[n] = nav.x_hat()
        self.act_log[n] = target.thrust_target_n if instant else plant.thrust_act
        self.cmd_log[n] = self.cmd_log[n - 1]
        self.pwm_log[n] = target.pwm_us

    def _control_step(self, k: int, t: float) -> int:
        """Call the controller at step k (time t); returns the plant steps until its
        command acts and leaves the command in ``_last_cmd``.

        Controller health: a non-finite estimate (the controller is not called), a
        non-finite command or one outside the health box never reaches the output layer;
        the safe command (:meth:`_safe_command`) acts instead and the reason is counted.
        Vehicle failsafes (:mod:`wievle_ocp.failsafe`): once the navigation failsafe has
        tripped, its behaviour flies instead of the controller (status "failsafe-hold", ...);
        the seabed guard caps the heave demand of whichever command it is.
        """
        ctrl, x = self.controller, self.plant.x
        self.x_log[k] = x
        reason = None
        if self.x_hat_log is not None:
            self.x_hat_log[k] = self.nav.x_hat()
            x_in = self.x_hat_log[k]
            if not np.isfinite(x_in).all():
                reason = "estimate_not_finite"
        else:
            x_in = self.x_log[k]
        elapsed = 0.0
        flown = False      # the navigation failsafe flies the vehicle instead of the controller
        health = self.nav.health() if self.nav is not None else None
        if reason is None and self.failsafe is not None:
            flown = self.failsafe.check(t, health, x_in)
            if flown:
                cmd = self.failsafe.command(x_in)
        if reason is None and not flown:
            tic = time.perf_counter()
            cmd = ctrl.step(t, x_in, self.ref_log[k])
            elapsed = time.perf_counter() - tic
            cmd = np.asarray(cmd, dtype=float)
            if cmd.shape != (4,):
                raise SimulationError(f"controller {ctrl.name!r} returned a command of shape "
                                      f"{cmd.shape} at t = {t:.3f} s; expected (4,) thrusts "
                                      "[N]")
        self.ctrl_s[k] = elapsed
        delay = self.clock.delay_s(elapsed)
        if delay > self.budget_s + 1e-12:
            self.overrun[k] = True
            delay = self.budget_s
            if reason is None and not flown:
                cmd = (np.asarray(ctrl.overrun(), dtype=float) if self.overrun_aware
                       else (self.cmd_log[k - 1] if k else np.zeros(4)))
        if reason is None and self.guard is not None and np.isfinite(cmd).all():
            cmd = self.guard.limit(t, x_in, cmd)
        if reason is None:
            if not np.isfinite(cmd).all():
                reason = "command_not_finite"
            elif (cmd < self._box_lo).any() or (cmd > self._box_hi).any():
                reason = "command_out_of_bounds"
        if reason is not None:
            self.invalid += 1
            self.invalid_reasons[reason] += 1
            cmd = self._safe_command()
        if self.reports_status:
            self.status_log[k] = (f"failsafe-{self.scenario.failsafe.behaviour}" if flown
                                  else ctrl.last_status)
        steps = math.ceil(delay / self.sched.plant_dt - 1e-9)
        self.delay_s[k] = steps * self.sched.plant_dt
        self.cmd_log[k] = cmd
        self._last_cmd = cmd
        return steps

    def _set_health_box(self, health: np.ndarray) -> None:
        """The thrust box [T_REV, T_FWD] x health [N] a command must lie in (to 1e-9 N):
        the limits of the controller's model (the output layer clips to the plant's) and
        the health the controller has been told of (nominal until a known fault)."""
        t = self.controller_params.thrusters
        self._health = np.array(health, dtype=float)
        self._box_lo = t.t_rev_n * self._health - BOX_TOL_N
        self._box_hi = t.t_fwd_n * self._health + BOX_TOL_N
        if self.law is not None:
            self.law.set_health(self._health)

    def _safe_command(self) -> np.ndarray:
        """The command that replaces an invalid one [N]: neutral (zero) thrust at the
        surface (plant depth below the hull radius), else the hover trim of the controller's
        model clipped to the health box."""
        if self.plant.x[2] < self.params.hull.radius_m:
            return np.zeros(4)
        if self._hover is None:
            self._hover = trim(self.controller_params, HOVER_DEPTH_M).thrust
        t = self.controller_params.thrusters
        return np.clip(self._hover, t.t_rev_n * self._health, t.t_fwd_n * self._health)

    def result(self, controller_preset: str) -> SimResult:
        p, sc = self.params, self.scenario
        base = SimResult(
            scenario=sc.name,
            controller=self.controller.name,
            preset=p.name,
            reference_kind=sc.reference_kind,
            t=self.t,
            x=self.x_log,
            reference=self.ref_log,
            thrust_cmd=self.cmd_log,
            thrust_act=self.act_log,
            pwm=self.pwm_log,
            controller_time_s=self.ctrl_s,
            t_min=p.thrusters.t_rev_n,
            t_max=p.thrusters.t_fwd_n,
            rho_kg_m3=p.hydrostatics.rho_kg_m3,
            controller_status=self.status_log,
            wall_clearance_m=sc.environment.clearance(self.x_log[:, 0:2], p.hull.radius_m),
            controller_preset=controller_preset,
            compute_delay_s=self.delay_s,
            overrun=self.overrun,
            invalid_commands=self.invalid,
            invalid_command_reasons=dict(self.invalid_reasons),
        )
        if self.law is not None:
            base = self._safety_result(base)
        if self.nav is None:
            return base
        result: NavSimResult = self.nav.result(base, self.x_hat_log)
        return result

    def _safety_result(self, base: SimResult) -> SafetyResult:
        """The result with the failsafe settings, its events and the seabed guard's."""
        events = list(self.failsafe.events) if self.failsafe is not None else []
        guard = self.guard
        if guard is not None and guard.first_t is not None:
            events.append(FailsafeEvent(guard.first_t, "seabed", f"heave demand capped to "
                                        f"stop at {guard.z_limit:g} m", "heave capped"))
        return SafetyResult(
            **{f.name: getattr(base, f.name) for f in fields(SimResult)},
            failsafe=asdict(self.scenario.failsafe) if self.failsafe is not None else {},
            failsafe_events=tuple(asdict(e) for e in sorted(events, key=lambda e: e.t)),
            seabed_guard_steps=guard.steps if guard is not None else 0,
        )
