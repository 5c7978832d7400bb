"""A run's files: ``timeseries.csv``, ``timeseries.npz``, ``metrics.json`` and the PNGs.

:func:`write_run` is the one writer of a run's folder (``wievle sim``, the built-in
scenarios of ``wievle all``). Each file is written atomically (:mod:`wievle_ocp.atomic`):

- ``timeseries.csv``: one column per entry of ``result.columns()`` (header in the first
  line, values with 9 significant digits);
- ``timeseries.npz``: the same columns at full precision, by name;
- ``metrics.json``: :func:`wievle_ocp.metrics.run_metrics` with the ``"version"`` field
  (:mod:`wievle_ocp.provenance`);
- ``position.png``, ``velocity.png``, ``attitude.png``, ``thrust.png``
  (:func:`wievle_ocp.plots.plot_result`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from wievle_ocp.atomic import atomic_write, atomic_write_text
from wievle_ocp.metrics import run_metrics
from wievle_ocp.plots import plot_result
from wievle_ocp.provenance import with_version
from wievle_ocp.results import SimResult


def write_run(result: SimResult, out_dir: str | Path, metrics: dict[str, Any] | None = None,
              plots: bool = True) -> list[Path]:
    """Write a run's files into ``out_dir`` (created if needed).

    Parameters
    ----------
    result : SimResult
        The run.
    out_dir : str or Path
        Its folder.
    metrics : dict, optional
        ``run_metrics(result)`` when the caller has already computed it (computed here
        otherwise).
    plots : bool
        Also draw the PNG figures.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cols = result.columns()
    header = ",".join(cols)
    data = np.column_stack(list(cols.values()))
    metrics = run_metrics(result) if metrics is None else metrics
    written = [
        atomic_write(out / "timeseries.csv",
                     lambda f: np.savetxt(f, data, delimiter=",", header=header, comments="",
                                          fmt="%.9g")),
        atomic_write(out / "timeseries.npz", lambda f: np.savez_compressed(f, **cols)),
        atomic_write_text(out / "metrics.json",
                          json.dumps(with_version(metrics), indent=2) + "\n"),
    ]
    if plots:
        written += plot_result(result, out)
    return written
