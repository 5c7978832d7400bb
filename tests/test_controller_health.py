"""Controller health in the harness: a non-finite estimate, a non-finite command or one
outside [T_REV, T_FWD] x health never reaches the output layer; the safe command (hover trim
of the controller's model submerged, zero thrust at the surface) acts and the reason is
counted; the run continues."""

import numpy as np
import pytest

from wievle_ocp.metrics import compute_metrics
from wievle_ocp.models.params import load_params
from wievle_ocp.models.trim import trim
from wievle_ocp.scenario import scenario_from_dict
from wievle_ocp.simulate import INVALID_REASONS, simulate

T_FWD = load_params("thesis").thrusters.t_fwd_n
HOVER = trim(load_params("thesis"), 5.0).thrust


def scenario(z: float = 5.0, **changes):
    """Open-loop 'off' on the thesis vehicle at depth z [m], 0.5 s at 100 Hz."""
    raw = {"name": "health", "preset": "thesis", "duration": 0.5,
           "initial": {"pose": [0.0, 0.0, z, 0.0]},
           "reference": {"kind": "thrust", "value": ["off"] * 4}}
    raw.update(changes)
    return scenario_from_dict(raw)


class Scripted:
    """Returns ``bad`` for 0.2 <= t < 0.3 s (10 calls at 100 Hz), else ``good`` [N]."""

    name = "scripted"
    dt = 0.01

    def __init__(self, bad, good=(0.0, 0.0, 0.0, 0.0)):
        self.bad, self.good = np.asarray(bad, dtype=float), np.asarray(good, dtype=float)
        self.calls = 0

    def reset(self, x0):
        pass

    def step(self, t, x_hat, reference):
        self.calls += 1
        return (self.bad if 0.2 <= t < 0.3 - 1e-9 else self.good).copy()


@pytest.mark.parametrize("bad, reason", [
    ([np.nan, 0.0, 0.0, 0.0], "command_not_finite"),
    ([0.0, np.inf, 0.0, 0.0], "command_not_finite"),
    ([0.0, 0.0, T_FWD + 1e-6, 0.0], "command_out_of_bounds"),
    ([-1e3, 0.0, 0.0, 0.0], "command_out_of_bounds"),
])
def test_a_bad_command_is_replaced_by_the_hover_trim_and_counted(bad, reason):
    res = simulate(scenario(), Scripted(bad))
    assert res.invalid_commands == 10
    assert res.invalid_command_reasons == {**dict.fromkeys(INVALID_REASONS, 0), reason: 10}
    np.testing.assert_allclose(res.thrust_cmd[20:30], np.tile(HOVER, (10, 1)))
    assert not res.thrust_cmd[30:].any()               # the run continued with its commands
    assert np.isfinite(res.x).all()
    assert compute_metrics(res)["invalid_command_reasons"][reason] == 10


def test_commands_on_the_limits_are_valid():
    res = simulate(scenario(), Scripted([T_FWD + 1e-10, -17.8487, 0.0, T_FWD]))
    assert res.invalid_commands == 0


def test_at_the_surface_the_safe_command_is_neutral_thrust():
    res = simulate(scenario(z=0.05), Scripted([np.nan] * 4, good=[1.0] * 4))  # z < 0.15 m
    assert res.invalid_commands == 10
    assert not res.thrust_cmd[20:30].any() and (res.thrust_cmd[30:-1] == 1.0).all()


def test_the_box_is_the_health_the_controller_was_told():
    """Told that thruster 1 is dead, a command of 1 N on it is out of bounds; the safe
    command is the trim clipped to the health box (0 on thruster 1)."""

    class Told(Scripted):
        def set_health(self, health):
            self.health = health

    sc = scenario(fault=[{"thruster": 1, "at": 0.0, "health": 0.0, "known": True}])
    res = simulate(sc, Told([1.0, 0.0, 0.0, 0.0]))
    assert res.invalid_command_reasons["command_out_of_bounds"] == 10
    np.testing.assert_allclose(res.thrust_cmd[25], [0.0, *HOVER[1:]])
    # a controller that is not told (no set_health) keeps the nominal box
    assert simulate(sc, Scripted([1.0, 0.0, 0.0, 0.0])).invalid_commands == 0


def test_a_non_finite_estimate_is_never_given_to_the_controller():
    """An EKF estimate poisoned with NaN from t = 0.2 s: the controller is not called, the
    safe command acts, and the run ends."""
    from wievle_ocp import estimator

    original = estimator.HarnessEstimator.x_hat

    def poisoned(self):
        x = original(self)
        return np.full_like(x, np.nan) if self._k * self.dt >= 0.2 - 1e-9 else x

    sc = scenario(estimator={"kind": "ekf"}, duration=0.4)
    ctrl = Scripted([0.0] * 4)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(estimator.HarnessEstimator, "x_hat", poisoned)
        res = simulate(sc, ctrl)
    assert res.invalid_command_reasons["estimate_not_finite"] == 20
    assert ctrl.calls == 20
    np.testing.assert_allclose(res.thrust_cmd[20:40], np.tile(HOVER, (20, 1)))
