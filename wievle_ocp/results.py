"""Simulation results: time series, saving (CSV, NPZ, metrics.json) and PNG figures.

Every file is written to a temporary name in the target folder and renamed into place, so a
results file is either complete or absent.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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

    def save(self, out_dir: str | Path, metrics: dict[str, Any] | None = None,
             plots: bool = True) -> list[Path]:
        """Write ``timeseries.csv``, ``timeseries.npz``, ``metrics.json`` and PNG plots.

        Returns the paths written.
        """
        from wievle_ocp.metrics import compute_metrics

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        cols = self.columns()
        header = ",".join(cols)
        data = np.column_stack(list(cols.values()))
        written = [
            atomic_write(out / "timeseries.csv",
                         lambda f: np.savetxt(f, data, delimiter=",", header=header,
                                              comments="", fmt="%.9g")),
            atomic_write(out / "timeseries.npz", lambda f: np.savez_compressed(f, **cols)),
            atomic_write_text(out / "metrics.json",
                              json.dumps(metrics or compute_metrics(self), indent=2) + "\n"),
        ]
        if plots:
            from wievle_ocp.plots import plot_result

            written += plot_result(self, out)
        return written


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "wb") -> Path:
    """Write through ``write(fileobj)`` into a temporary file, then rename onto ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


@contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """A staging folder that replaces ``path`` when the block ends without an exception.

    A study writes its files into the yielded folder; at the end the previous ``path``
    (if any) is moved aside, the staging folder renamed onto ``path`` and the old one
    removed. An exception (or Ctrl-C) removes the staging folder and leaves ``path`` as it
    was: the results are the previous run's or this run's, never a mixture.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".stage"))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".old"))
        os.replace(path, old / path.name)
    os.replace(stage, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def atomic_write_text(path: Path, text: str) -> Path:
    """Atomically write a text file."""
    return atomic_write(path, lambda f: f.write(text), mode="w")
