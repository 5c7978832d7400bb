"""Regressions the rest of the suite did not catch (issue 14): each test names the bug it
is there for and checks it against an oracle that is not the code under test."""

import dataclasses

import numpy as np
import pytest

from controllers import make_controller
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate


def _short(name: str, duration: float):
    return dataclasses.replace(load_scenario(name), duration=duration)


# --------------------------------------------------------------------------- yaw wrap

@pytest.mark.parametrize("controller", ["lqr", "mpc-linear", "nmpc-rt"])
def test_a_yaw_step_across_180_deg_turns_the_short_way(controller):
    """``yaw-wrap``: 170 -> -170 deg is a 20 deg turn to starboard (psi increasing through
    180 deg). A yaw error left unwrapped (340 deg) turns the other way, so the yaw read off
    the logged state, unwrapped here with NumPy, leaves [0, 40] deg at once."""
    result = simulate(_short("yaw-wrap", 6.0), controller)
    turned = np.degrees(np.unwrap(result.x[:, 5]) - result.x[0, 5])
    assert turned.min() > -2.0 and turned.max() < 40.0
    assert turned[-1] == pytest.approx(20.0, abs=2.0)


# --------------------------------------------------------------------------- thrust bounds

@pytest.mark.parametrize("controller, scenario_name", [("mpc-linear", "translate-30m"),
                                                       ("nmpc-rt", "pose-fig35")])
def test_every_planned_thrust_is_inside_the_bounds_before_the_final_clip(controller,
                                                                         scenario_name):
    """The MPCs' optimisations carry [T_REV, T_FWD] (x health) themselves: every thrust of
    every plan (``HorizonController._plan``, what the solver returned, before the clip in
    ``_emit``) is inside them. The scenarios drive the thrusters to their forward bound
    (a plan within 0.2 N of it); with the bounds removed from the optimisation the plans
    leave the box although the clipped commands never do."""
    scenario = _short(scenario_name, 4.0)
    params = scenario.vehicle_params()
    ctrl = make_controller(controller, params, "pose", 1.0 / scenario.controller_hz,
                           scenario.environment)
    plans = []
    step = ctrl.step

    def recording_step(t, x_hat, reference):
        out = step(t, x_hat, reference)
        if ctrl._plan is not None and ctrl.last_status in ("ok", "rt", "maxiter"):
            plans.append(np.array(ctrl._plan, copy=True))
        return out

    ctrl.step = recording_step
    simulate(scenario, ctrl)
    planned = np.concatenate(plans)
    lo, hi = params.thrusters.t_rev_n, params.thrusters.t_fwd_n
    assert len(plans) > 20
    assert planned.min() >= lo - 1e-6 and planned.max() <= hi + 1e-6
    assert planned.max() >= hi - 0.2       # the bound is active: the test can see it go
