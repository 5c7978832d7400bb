"""The logs of one closed-loop run (:class:`SimResult`): data only.

Computing its metrics (:mod:`wievle_ocp.metrics`), drawing it (:mod:`wievle_ocp.plots`) and
writing its files (:mod:`wievle_ocp.run_files`) are other modules' jobs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wievle_ocp.models.dynamics import STATE_NAMES_6DOF


@dataclass(frozen=True)
class SimResult:
    """Logs of one closed-loop run, sampled at the control rate.

    Attributes
    ----------
    t : (n,) array
        Time [s].
    x : (n, 12) array
        True 6-DOF state (state order of docs/design.md, Conventions; SI).
    reference : (n, 4) array
        Reference in SI (pose yaw in rad).
    thrust_cmd : (n, 4) array
        Controller output [N], before the output layer.
    thrust_act : (n, 4) array
        Thrust the thrusters gave [N].
    pwm : (n, 4) array
        ESC pulse widths [us].
    controller_time_s : (n - 1,) array
        Wall time of each controller call [s].
    t_min, t_max : float
        Thrust limits [N].
    rho_kg_m3 : float
        Water density of the run (for the energy metric).
    controller_status : (n - 1,) str array
        Per control step, the controller's ``last_status`` ("ok", "fallback-hover", ...);
        empty for controllers that report none.
    wall_clearance_m : (n,) array
        Closest hull-to-wall distance [m] (negative: in the wall); +inf without walls.
    controller_preset : str
        The vehicle model the controller was designed with ("" when it is the plant's).
    compute_delay_s : (n - 1,) array
        Time from each measurement to its command reaching the plant [s]
        (:mod:`wievle_ocp.compute`; zeros without a compute model).
    overrun : (n - 1,) bool array
        Commands whose computation overran the budget (the fallback acted instead).
    invalid_commands : int
        Commands replaced by the safe command (hover trim, or zero thrust at the surface):
        a non-finite estimate, a non-finite command or one outside [T_REV, T_FWD] x health.
    invalid_command_reasons : dict of str to int
        ``invalid_commands`` per reason (``wievle_ocp.simulate.INVALID_REASONS``).
    """

    scenario: str
    controller: str
    preset: str
    reference_kind: str
    t: np.ndarray
    x: np.ndarray
    reference: np.ndarray
    thrust_cmd: np.ndarray
    thrust_act: np.ndarray
    pwm: np.ndarray
    controller_time_s: np.ndarray
    t_min: float
    t_max: float
    rho_kg_m3: float
    controller_status: np.ndarray
    wall_clearance_m: np.ndarray
    controller_preset: str = ""
    compute_delay_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    overrun: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    invalid_commands: int = 0
    invalid_command_reasons: dict[str, int] = field(default_factory=dict)

    def columns(self) -> dict[str, np.ndarray]:
        """Named columns of the time series (the CSV's header and data)."""
        cols = {"t_s": self.t}
        for i, name in enumerate(STATE_NAMES_6DOF):
            cols[name] = self.x[:, i]
        for i in range(4):
            cols[f"ref_{i + 1}"] = self.reference[:, i]
        for label, arr in (("T_cmd", self.thrust_cmd), ("T_act", self.thrust_act),
                           ("pwm", self.pwm)):
            for i in range(4):
                cols[f"{label}_{i + 1}"] = arr[:, i]
        if np.isfinite(self.wall_clearance_m).any():
            cols["wall_clearance_m"] = self.wall_clearance_m
        return cols
