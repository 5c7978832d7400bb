"""A run's files (wievle_ocp/run_files.py): what is written, and that it reads back as the run."""

import importlib.metadata
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from wievle_ocp import provenance
from wievle_ocp.metrics import compute_metrics
from wievle_ocp.results import SimResult
from wievle_ocp.run_files import write_run
from wievle_ocp.scenario import load_scenario, scenario_from_dict
from wievle_ocp.simulate import simulate

STATES = ["x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r"]  # docs/design.md
FIGURES = {"position.png", "velocity.png", "attitude.png", "thrust.png"}
METRIC_KEYS = {  # the wievle_ocp/metrics.py docstring
    "rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_pct",
    "final_position_error_m", "final_yaw_error_deg", "iae", "energy_j",
    "saturation_fraction", "max_depth_deviation_m", "thrust_min_n", "thrust_max_n",
    "controller_ms_median", "controller_ms_p95",
}
REPO = Path(__file__).resolve().parents[1]
# %.9g keeps 9 significant digits: a relative error below 5e-9 of each value
CSV_RTOL, CSV_ATOL = 1e-8, 1e-12


def _read_csv(path):
    header = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, j] for j, name in enumerate(header)}


def head_commit():
    """``git rev-parse --short HEAD`` of the checkout the tests run from (None outside one)."""
    try:
        git = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO,
                             capture_output=True, text=True, check=False)
    except OSError:                                 # no git
        return None
    return git.stdout.strip() if git.returncode == 0 else None


@pytest.fixture(scope="module")
def surge(tmp_path_factory):
    """The open-loop surge pulse (a plain SimResult), the folder write_run wrote, and the
    checkout's HEAD just before and after (a commit in between is either)."""
    result = simulate(load_scenario("ol-surge-pos"))
    assert type(result) is SimResult
    out = tmp_path_factory.mktemp("surge")
    provenance.version_info.cache_clear()          # asked of git again, at this write
    before = head_commit()
    written = write_run(result, out)
    return result, out, written, {before, head_commit()}


def test_a_run_writes_its_files_and_nothing_else(surge):
    _, out, written, _ = surge
    expected = {"timeseries.csv", "timeseries.npz", "metrics.json", *FIGURES}
    assert {p.name for p in written} == expected
    assert {p.name for p in out.iterdir()} == expected          # no temporaries left
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_time_series_reads_back_as_the_run(surge):
    """Every column of the CSV and the NPZ, by name, against the result's own arrays."""
    result, out, _, _ = surge
    expected = {"t_s": result.t, **{n: result.x[:, i] for i, n in enumerate(STATES)}}
    for label, arr in (("ref", result.reference), ("T_cmd", result.thrust_cmd),
                       ("T_act", result.thrust_act), ("pwm", result.pwm)):
        expected |= {f"{label}_{i + 1}": arr[:, i] for i in range(4)}
    csv = _read_csv(out / "timeseries.csv")
    assert list(csv) == list(expected)          # the documented order; no walls, no column
    for name, values in expected.items():
        np.testing.assert_allclose(csv[name], values, rtol=CSV_RTOL, atol=CSV_ATOL,
                                   err_msg=name)
    npz = np.load(out / "timeseries.npz")
    assert sorted(npz.files) == sorted(expected)
    for name, values in expected.items():
        assert np.array_equal(npz[name], values), name


def test_metrics_json_is_the_runs_metrics_and_the_version(surge):
    result, out, _, heads = surge
    written = json.loads((out / "metrics.json").read_text())
    version = written.pop("version")
    assert written == json.loads(json.dumps(compute_metrics(result)))
    assert METRIC_KEYS <= set(written)
    assert version["wievle-ocp"] == importlib.metadata.version("wievle-ocp")
    if heads == {None}:           # not run from a checkout (or no git)
        assert "commit" not in version
    else:
        assert version["commit"] in heads


def test_a_run_with_an_estimator_and_walls_writes_its_extra_columns_and_sections(tmp_path):
    """The estimate's columns and the wall clearance in the CSV; metrics.json's
    ``"estimator"`` errors recomputed from the written estimate and truth, its
    ``"failsafe"`` section with the scenario's settings."""
    scenario = scenario_from_dict({
        "name": "ekf-walls", "preset": "physical", "duration": 3.0,
        "initial": {"pose": [0.0, 0.5, 5.0, 0.0]},
        "reference": {"kind": "pose", "value": [0.0, 0.5, 5.0, 0.0]},
        "constraints": {"wall": [{"point": [0.0, 0.0], "normal": [0.0, 1.0]}]}})
    result = simulate(scenario, estimator="ekf")
    write_run(result, tmp_path, plots=False)
    assert {p.name for p in tmp_path.iterdir()} == {"timeseries.csv", "timeseries.npz",
                                                     "metrics.json"}
    csv = _read_csv(tmp_path / "timeseries.csv")
    np.testing.assert_allclose(csv["wall_clearance_m"], result.wall_clearance_m,
                               rtol=CSV_RTOL, atol=CSV_ATOL)
    for i, name in enumerate(STATES):
        np.testing.assert_allclose(csv[f"{name}_hat"], result.x_hat[:, i], rtol=CSV_RTOL,
                                   atol=CSV_ATOL)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    err = np.column_stack([csv[f"{n}_hat"] - csv[n] for n in ("x", "y", "z")])
    rms = np.sqrt(np.mean(np.sum(err**2, axis=1)))
    # the CSV's 9 digits of positions ~5 m: 5e-8 m on errors of centimetres
    assert metrics["estimator"]["position_error_rms_m"] == pytest.approx(rms, rel=1e-5)
    assert metrics["estimator"]["kind"] == "ekf"
    assert metrics["failsafe"]["behaviour"] == scenario.failsafe.behaviour
    assert metrics["failsafe"]["events"] == list(result.failsafe_events)
    assert metrics["min_wall_clearance_m"] == pytest.approx(result.wall_clearance_m.min())
