"""wievle excite: the experiment flies as written, stays in the pool, replays from its CSV.

Oracles: the pool geometry and thrust limits given on the command line, the simulated run
of the written scenario (not the optimiser's own check), and the reference the harness
logged. The end-to-end identification from an excitation is tests/test_identification.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wievle_ocp.cli import main
from wievle_ocp.identification.estimate import covariance
from wievle_ocp.identification.excite import (
    AXES,
    Design,
    ExciteSettings,
    Pool,
    evaluate,
    frequencies,
)
from wievle_ocp.identification.model import parse_fit
from wievle_ocp.models import load_params
from wievle_ocp.scenario import load_scenario

PARAMS = load_params("physical")
FIT = ["drag.force_coefficient", "mass.added_mass_kg[0]", "thrusters.lag_s"]
POOL = ["--pool", "5.0", "3.5", "--depth", "1.0", "2.6", "--thrust-fraction", "0.8"]
SMALL = ["--population", "5", "--generations", "1", "--seed", "3"]


@pytest.fixture(scope="module")
def design(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("excite") / "design"
    assert main(["excite", "--preset", "physical", "--fit", *FIT, "--duration", "20",
                 *POOL, *SMALL, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def flown(design: Path) -> Path:
    """`wievle sim` of the written scenario, as it is."""
    out = design.parent / "flown"
    assert main(["sim", str(design / "excitation.toml"), "--out", str(out)]) == 0
    return out


def test_excitation_flies_inside_the_pool(flown: Path) -> None:
    """The hull stays inside the 5 x 3.5 m box, the centre in the 1.0-2.6 m band, every
    thrust command within 80 % of the limits, in the run of the written file."""
    data = np.genfromtxt(flown / "timeseries.csv", delimiter=",", names=True)
    r = PARAMS.hull.radius_m
    assert np.all(np.abs(data["x"]) <= 2.5 - r) and np.all(np.abs(data["y"]) <= 1.75 - r)
    assert 1.0 <= data["z"].min() and data["z"].max() <= 2.6
    cmd = np.column_stack([data[f"T_cmd_{i}"] for i in range(1, 5)])
    t = PARAMS.thrusters
    assert cmd.max() <= 0.8 * t.t_fwd_n and cmd.min() >= 0.8 * t.t_rev_n
    # and it is an excitation: every axis moves by more than 10 cm / 5 deg
    for axis, moved in (("x", 0.1), ("y", 0.1), ("z", 0.1), ("psi", np.radians(5.0))):
        assert np.ptp(data[axis]) > moved, axis
    metrics = json.loads((flown / "metrics.json").read_text())
    assert metrics["min_wall_clearance_m"] > 0.0 and metrics["invalid_commands"] == 0


def test_csv_is_the_flown_reference(design: Path, flown: Path) -> None:
    """excitation.csv (what the vehicle replays) is the scenario's reference: the steps
    the loader reads and the reference the harness logged."""
    rows = np.loadtxt(design / "excitation.csv", delimiter=",", skiprows=1)
    sc = load_scenario(design / "excitation.toml")
    times, values = sc.reference_table(PARAMS)
    np.testing.assert_allclose(rows[:, 0], times, atol=1e-9)
    np.testing.assert_allclose(rows[:, 1:4], values[:, :3], atol=1e-12)
    np.testing.assert_allclose(np.radians(rows[:, 4]), values[:, 3], atol=1e-12)
    data = np.genfromtxt(flown / "timeseries.csv", delimiter=",", names=True)
    k = np.searchsorted(rows[:, 0], data["t_s"] + 1e-9, side="right") - 1
    np.testing.assert_allclose(data["ref_1"], rows[k, 1], atol=1e-9)
    np.testing.assert_allclose(data["ref_3"], rows[k, 3], atol=1e-9)


def test_expected_ci_file(design: Path, capsys: pytest.CaptureFixture) -> None:
    rep = json.loads((design / "expected_ci.json").read_text())
    names = ["drag.force_coefficient", "mass.added_mass_kg[0]", "thrusters.lag_s"]
    assert list(rep["estimates"]) == names
    for name in names:
        e = rep["estimates"][name]
        assert e["ci95_low"] < e["value"] < e["ci95_high"]
        assert e["ci95_relative"] < 0.05, name       # the design makes them identifiable
    assert rep["unidentifiable"] == []
    assert rep["criterion"]["evaluations"] == 10      # 5 candidates x (1 + 1 generation)
    assert rep["criterion"]["log_det"] >= max(r["log_det"] for r in rep["history"]
                                              if r["objective"] < 1e6)


def test_same_seed_same_design(tmp_path: Path) -> None:
    """The same seed gives the same experiment in one process and on a pool of two."""
    argv = ["excite", "--preset", "physical", "--fit", *FIT, "--duration", "12", *POOL,
            "--population", "5", "--generations", "0", "--seed", "7"]
    assert main([*argv, "--jobs", "1", "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--jobs", "2", "--out", str(tmp_path / "b")]) == 0
    a, b = ((tmp_path / d / "excitation.toml").read_text() for d in "ab")
    assert a == b


@pytest.mark.parametrize(("f_max", "top"), [(0.6, 0.6), (0.3, 17 / 40.0)])
def test_axes_get_distinct_frequencies(f_max: float, top: float) -> None:
    """Every excited axis has its own harmonics of 1 / T, none shared, from 2 / T up to
    f_max; a band of fewer harmonics than components (0.3 Hz x 40 s: 2..12 for 16) is
    widened to the 16 harmonics 2..17."""
    settings = ExciteSettings("physical", tuple(FIT), 40.0)
    freqs = frequencies(Design((1.0, 1.0, 0.5, 30.0), f_max, 0), settings)
    assert set(freqs) == set(AXES)
    allf = np.concatenate(list(freqs.values()))
    assert len(np.unique(allf)) == allf.size == 4 * settings.sines_per_axis
    np.testing.assert_allclose(allf * 40.0, np.round(allf * 40.0), atol=1e-9)
    assert allf.min() == pytest.approx(2 / 40.0) and allf.max() == pytest.approx(top)


def _one_line(capsys: pytest.CaptureFixture, argv: list[str], *words: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("wievle: error:"), err
    for w in words:
        assert w in err, err


def test_log_rate_widens_the_expected_intervals() -> None:
    """One candidate evaluated with its run logged at 100 Hz and thinned to 2 Hz (every 50th
    sample, --log-rate 2): the expected 1-sigma of each parameter grows, by at most
    sqrt(50) (x 1.1: the held 2 Hz input moves the linearisation): the 2 Hz samples are 1
    in 50 of the same samples with the same noise, and the information of a subset of
    independent samples is at most the whole's and at least its share."""
    pool = Pool(length_m=5.0, width_m=3.5, depth_min_m=1.0, depth_max_m=2.6)
    fit = parse_fit(PARAMS, FIT)
    sigma = {}
    for rate in (None, 2.0):
        settings = ExciteSettings("physical", tuple(FIT), 20.0, axes=("x", "y", "z"),
                                  log_rate_hz=rate)
        row = evaluate((settings, pool, (0.6, 0.6, 0.6, -0.5, 2.0)))
        cov, _, _ = covariance(np.asarray(row["information"]), fit)
        sigma[rate] = np.sqrt(np.diag(cov))
    ratio = sigma[2.0] / sigma[None]
    assert np.all(ratio > 1.0) and np.all(ratio < 1.1 * np.sqrt(50.0)), ratio


def test_bad_requests_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    base = ["excite", "--preset", "physical", "--duration", "20", "--out", str(tmp_path / "o")]
    _one_line(capsys, [*base, "--fit", "thrusters.azimuth_deg"], "not a fittable")
    _one_line(capsys, [*base, "--fit", *FIT, "--axes", "roll"], "--axes", "roll")
    _one_line(capsys, [*base, "--fit", *FIT, "--pool", "0.8", "4"], "--pool", "no room")
    _one_line(capsys, [*base, "--fit", *FIT, "--log-rate", "0"], "--log-rate", "(0, 100]")
    # a thrust budget no candidate can keep: found by simulating, not by the bounds
    _one_line(capsys, [*base, "--fit", *FIT, "--thrust-fraction", "0.02", "--population",
                       "5", "--generations", "0"], "no candidate", "stayed within")
    assert not (tmp_path / "o").exists()
