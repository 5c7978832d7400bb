"""PNG figures: a run's (position, velocity, attitude, thrust against its limits), and
:func:`save_figure`, how every figure of the toolkit is written (atomically, then closed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wievle_ocp.atomic import atomic_write  # noqa: E402
from wievle_ocp.results import SimResult  # noqa: E402


def save_figure(fig: plt.Figure, path: Path, dpi: int = 110) -> Path:
    """Write ``fig`` as a PNG at ``dpi`` to ``path`` (atomically), close it, return ``path``."""
    atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi))
    plt.close(fig)
    return path


def plot_result(result: SimResult, out_dir: Path) -> list[Path]:
    """Write ``position.png``, ``velocity.png``, ``attitude.png`` and ``thrust.png``."""
    t, x, ref = result.t, result.x, result.reference
    title = f"{result.scenario} - {result.controller} ({result.preset})"
    paths = []

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, (ax, label) in enumerate(zip(axes, ("x", "y", "z (depth)"), strict=True)):
        ax.plot(t, x[:, i], label="actual")
        if result.reference_kind == "pose":
            ax.plot(t, ref[:, i], "--", label="reference")
        ax.set_ylabel(f"{label} [m]")
        ax.grid(True)
    axes[2].invert_yaxis()
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    paths.append(save_figure(fig, out_dir / "position.png"))

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 8))
    for j, (ax, col, label) in enumerate(zip(axes, (6, 7, 8, 11),
                                             ("u [m/s]", "v [m/s]", "w [m/s]", "r [rad/s]"),
                                             strict=True)):
        ax.plot(t, x[:, col], label="actual")
        if result.reference_kind == "velocity":
            ax.plot(t, ref[:, j], "--", label="reference")
        ax.set_ylabel(label)
        ax.grid(True)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    paths.append(save_figure(fig, out_dir / "velocity.png"))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7))
    for i, (ax, label) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
        ax.plot(t, np.degrees(x[:, 3 + i]), label="actual")
        if result.reference_kind == "pose" and i == 2:
            ax.plot(t, np.degrees(ref[:, 3]), "--", label="reference")
        ax.set_ylabel(f"{label} [deg]")
        ax.grid(True)
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    paths.append(save_figure(fig, out_dir / "attitude.png"))

    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(8, 8))
    for i, ax in enumerate(axes):
        ax.plot(t, result.thrust_cmd[:, i], label="commanded")
        ax.plot(t, result.thrust_act[:, i], label="actual")
        ax.axhline(result.t_max, color="k", ls=":", lw=1, label="limits")
        ax.axhline(result.t_min, color="k", ls=":", lw=1)
        ax.set_ylabel(f"T{i + 1} [N]")
        ax.grid(True)
    axes[0].legend(loc="best", fontsize="small")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    paths.append(save_figure(fig, out_dir / "thrust.png"))
    return paths
