"""The ``wievle`` command line.

    wievle scenarios                         list the built-in scenarios
    wievle sim SCENARIO [--controller NAME] [--preset P] [--controller-model M]
               [--compute none|measured|MS] [--slowdown K] [--out DIR]
    wievle report controllability [--preset NAME|PATH ...] [--out DIR]
    wievle bench sim [--runs N] [--json F]   simulation speed: open-loop hover, closed loop
                                             with pid and nmpc-rt (real-time factors)
    wievle study ekf [--runs N] [--quick] [--out DIR]   INS/EKF dead-reckoning study
    wievle study control [--quick] [--preset P] [--runs N] [--seed S] [--jobs N]
                         [--scheduler ADDR] [--compute-profile F] [--out DIR]
                                             PID vs MPC: nominal cases and the off-nominal
                                             Monte Carlo
    wievle bench ekf [--runs N]              EKF predict/update time, Monte Carlo runs/min
    wievle bench mpc [--runs N] [--json FILE]   per-step MPC / LQR time and iterations
    wievle bench nlp [--json FILE]           nmpc's plans against the OCP solved by IPOPT
    wievle bench reliability [--runs N] [--jobs N] [--json FILE]   reliability campaigns
    wievle all [--quick] [--out DIR]         the main job: every study, then results/index.md

Bad input exits with status 2 and one line naming the file and the field
(``wievle --debug ...`` shows its traceback); any other error is an internal failure and
shows its traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from wievle_ocp import __version__
from wievle_ocp.bridge.command import add_parser as add_sitl_parser
from wievle_ocp.cache_command import add_parser as add_cache_parser
from wievle_ocp.compute import as_table, compute_model
from wievle_ocp.controllers import controller_names
from wievle_ocp.export import add_parser as add_export_parser
from wievle_ocp.identification.command import add_parser as add_identify_parser
from wievle_ocp.models.validation import InputError, did_you_mean
from wievle_ocp.scenario import Scenario, load_scenario, scenario_names
from wievle_ocp.tuning.command import add_parser as add_tune_parser
from wievle_ocp.vehicle_logs.command import add_parser as add_log_parser

# The command functions import their study (and `wievle sim --tlog` its writer) when they
# run, not here: the studies and pymavlink add ~0.1-0.2 s that `wievle --help`, `wievle
# scenarios` and every other command would otherwise wait for.

# Bad input: one line and exit status 2 (`wievle --debug` shows the traceback). Anything
# else is an internal failure and keeps its traceback.
USER_ERRORS = (InputError, FileNotFoundError)


def _cmd_scenarios(args: argparse.Namespace) -> int:
    for name in scenario_names():
        sc = load_scenario(name)
        print(f"{name:24s} {sc.controller:12s} {sc.description}")
    return 0


def _sim_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario of ``wievle sim`` with the flags' changes (each checked before any
    simulation)."""
    scenario = load_scenario(args.scenario)
    if args.preset is not None:
        scenario = scenario.with_preset(args.preset)
    if args.controller_model is not None:
        scenario = scenario.with_controller_model(args.controller_model)
    scenario = scenario.with_tuning(args.mpc_settings, args.gains)
    if args.compute is not None or args.slowdown is not None:
        table = as_table(scenario.compute)
        if args.compute is not None:
            try:
                table["delay"] = float(args.compute)
            except ValueError:
                table["delay"] = args.compute
        if args.slowdown is not None:
            table["slowdown"] = args.slowdown
        scenario = replace(scenario, compute=compute_model(table, "--compute/--slowdown"))
    return scenario


def _cmd_sim(args: argparse.Namespace) -> int:
    scenario = _sim_scenario(args)
    folder = scenario.name if args.preset is None else f"{scenario.name}-{Path(args.preset).stem}"
    out = Path(args.out) if args.out else Path("results") / "sim" / folder
    from wievle_ocp.studies.main_job import run_scenario

    metrics = run_scenario(scenario, args.controller, out, args.estimator)
    keys = ("final_position_error_m", "final_yaw_error_deg", "rise_time_s",
            "settling_time_s", "overshoot_pct", "steady_state_error_pct",
            "max_depth_deviation_m", "crabbing_deg", "saturation_fraction", "energy_j")
    summary = ", ".join(f"{k}={metrics[k]:.4g}" for k in keys if metrics.get(k) is not None)
    model = f", controller model {metrics['controller_model']}" \
        if "controller_model" in metrics else ""
    print(f"{scenario.name} [{metrics['controller']}, {metrics['preset']}{model}]: {summary}")
    if scenario.compute.active:
        print(f"compute: delay median {metrics['compute_delay_ms_median']:.3g} ms, p95 "
              f"{metrics['compute_delay_ms_p95']:.3g} ms, {metrics['compute_overruns']} "
              "overruns")
    if "estimator" in metrics:
        est = metrics["estimator"]
        print(f"estimator {est['kind']} ({est['suite']}, {est['imu']}, gps {est['gps']}): "
              f"position error rms {est['position_error_rms_m']:.3g} m, "
              f"rejections {est['rejections']}")
    for event in metrics.get("failsafe", {}).get("events", []):
        print(f"failsafe: t = {event['t']:.2f} s {event['reason']} ({event['detail']}): "
              f"{event['action']}")
    print(f"wrote {out}/ (timeseries.csv, timeseries.npz, metrics.json, *.png)")
    if args.tlog:
        from wievle_ocp.identification.tlog import write_tlog

        with np.load(out / "timeseries.npz") as npz:
            write_tlog(args.tlog, dict(npz), scenario.vehicle_params())
        print(f"wrote {args.tlog} (MAVLink telemetry log of the run)")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.runs < 1:
        raise InputError(f"--runs: must be >= 1, got {args.runs}")
    if args.what == "reliability":
        from wievle_ocp.studies.reliability import command

        return command(args)
    if args.what == "ekf":
        return _cmd_bench_ekf(args)
    if args.what == "mpc":
        return _cmd_bench_mpc(args)
    if args.what == "nlp":
        from wievle_ocp.studies.nlp_bench import run as run_nlp

        run_nlp(args.json)
        return 0
    from wievle_ocp.studies.sim_bench import run

    run(args.runs, args.json)
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from wievle_ocp.studies.controllability import write_report

    out = Path(args.out or "results/controllability")
    paths = write_report(args.preset or ["thesis", "physical"], out, args.horizon)
    print(f"wrote {len(paths)} files to {out}/ (report.md, report.json, *.png)")
    return 0


# --------------------------------------------------------------------------- EKF study
def _cmd_study(args: argparse.Namespace) -> int:
    if args.what == "control":
        from wievle_ocp.studies.control import write_report as write_control_report

        for name in args.mc_controllers or ():
            if name not in controller_names():
                raise InputError(f"--mc-controllers: unknown {name!r}"
                                 f"{did_you_mean(name, controller_names())} (available: "
                                 f"{controller_names()})")

        preset = args.preset or "thesis"
        out = Path(args.out or ("results/control" if preset == "thesis"
                                else f"results/control-{Path(preset).stem}"))
        paths = write_control_report(out, args.quick, jobs=args.jobs, preset=preset,
                                     runs=args.runs, seed=args.seed,
                                     scheduler=args.scheduler, profile=args.compute_profile,
                                     mc_controllers=args.mc_controllers)
    else:
        from wievle_ocp.studies.ekf import write_report

        if args.runs is not None and args.runs < 2:
            raise InputError(f"--runs: the EKF study needs >= 2 runs, got {args.runs}")
        out = Path(args.out or "results/ekf")
        paths = write_report(out, args.runs, args.quick)
    print(f"wrote {len(paths)} files to {out}/ (report.md, report.json, *.png)")
    return 0


def _cmd_bench_ekf(args: argparse.Namespace) -> int:
    from wievle_ocp.studies.ekf import run_bench

    run_bench(args.runs, args.json)
    return 0


# --------------------------------------------------------------------------- MPC bench
def _cmd_bench_mpc(args: argparse.Namespace) -> int:
    from wievle_ocp.studies.mpc_bench import run

    run(args.osqp_eps, cold=not args.no_cold, json_path=args.json, runs=args.runs)
    return 0


def _cmd_all(args: argparse.Namespace) -> int:
    from wievle_ocp.studies.main_job import run_all

    run_all(Path(args.out), args.quick)
    return 0


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``wievle sim: error: ...``), exit 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``wievle`` command."""
    parser = _Parser(prog="wievle", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"wievle-ocp {__version__}",
                        help="print the installed version and exit")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a bad "
                        "input error too")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("scenarios", help="list the built-in scenarios")
    p.set_defaults(func=_cmd_scenarios)

    p = sub.add_parser("sim", help="simulate a scenario")
    p.add_argument("scenario", help="built-in scenario name or path to a scenario TOML")
    p.add_argument("--controller", help="controller name (default: the scenario's)")
    p.add_argument("--out", help="output folder (default: results/sim/NAME)")
    p.add_argument("--estimator", choices=["truth", "ekf"],
                   help="what the controller sees (default: the scenario's, else truth)")
    p.add_argument("--preset", help="fly the scenario with this vehicle preset (name or TOML "
                   "path) instead of its own")
    p.add_argument("--controller-model", help="preset name or parameter TOML the controller "
                   "designs with (model mismatch; the plant stays the scenario's)")
    p.add_argument("--compute", help="computation delay: none, measured or a number of ms "
                   "(default: the scenario's [compute], else none)")
    p.add_argument("--slowdown", type=float, help="measured solve time x this (a slower "
                   "embedded computer; docs/compute.md)")
    p.add_argument("--mpc-settings", metavar="FILE", help="MPC/LQR settings TOML (or preset "
                   "name) instead of the controller model's controllers/mpc/<preset>.toml")
    p.add_argument("--gains", metavar="FILE", help="PID gains TOML (or preset name) instead "
                   "of the controller model's controllers/gains/<preset>.toml")
    p.add_argument("--tlog", help="also write the run as a MAVLink .tlog (identification/tlog.py)")
    p.set_defaults(func=_cmd_sim)

    p = sub.add_parser("bench", help="benchmarks that print timings")
    p.add_argument("what", choices=["sim", "ekf", "mpc", "nlp", "reliability"],
                   help="what to benchmark (reliability: studies/reliability.py; nlp: "
                   "studies/nlp_bench.py)")
    p.add_argument("--runs", type=int, default=5, help="repetitions (default 5; mpc: "
                   "closed-loop runs per variant; reliability: random scenarios, e.g. 1000)")
    p.add_argument("--jobs", type=_positive_int, help="reliability: local worker processes "
                   "(default: all cores)")
    p.add_argument("--json", help="also write the figures to this JSON file")
    p.add_argument("--osqp-eps", type=float, help="mpc: OSQP tolerance instead of the "
                   "preset's (controllers/mpc/<preset>.toml)")
    p.add_argument("--no-cold", action="store_true", help="mpc: skip the construction "
                   "timings (a cold one compiles every variant: minutes)")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("report", help="analysis reports")
    p.add_argument("what", choices=["controllability"], help="which report")
    p.add_argument("--preset", nargs="+", help="preset names or TOML paths "
                   "(default: thesis physical)")
    p.add_argument("--horizon", type=float, default=5.0, help="Gramian horizon [s] (default 5)")
    p.add_argument("--out", help="output folder (default: results/controllability)")
    p.set_defaults(func=_cmd_report)

    p = sub.add_parser("study", help="studies that write reports")
    p.add_argument("what", choices=["ekf", "control"],
                   help="ekf: dead reckoning; control: PID vs MPC")
    p.add_argument("--runs", type=_non_negative_int,
                   help="Monte Carlo runs per configuration (ekf) or per family and "
                   "controller (control); default 20, with --quick 4 (ekf) or 2 (control)")
    p.add_argument("--quick", action="store_true",
                   help="ekf: 3 min missions, 4 runs; control: 2 scenarios, 3 controllers, "
                   "2 Monte Carlo runs per family on one target")
    p.add_argument("--seed", type=_non_negative_int, default=0,
                   help="control: seed of the Monte Carlo draws (default 0)")
    p.add_argument("--jobs", type=_positive_int, help="control: local worker processes "
                   "(default: all cores)")
    p.add_argument("--scheduler", help="control: Dask scheduler address (tcp://host:port): "
                   "run the cases on that cluster (pip install -e '.[cluster]')")
    p.add_argument("--mc-controllers", nargs="+", metavar="NAME", help="control: the "
                   "controllers of the Monte Carlo (default: all of the nominal cases)")
    p.add_argument("--compute-profile", type=Path, help="control: solve-time profiles "
                   "(compute_profile.json of an earlier run) instead of measuring them, so "
                   "that a rerun gives the same report.json")
    p.add_argument("--preset", help="control: vehicle preset name or TOML path the scenarios "
                   "are flown with (default thesis; results/control-<preset>)")
    p.add_argument("--out", help="output folder (default: results/ekf or results/control)")
    p.set_defaults(func=_cmd_study)

    add_identify_parser(sub)
    add_export_parser(sub)
    add_tune_parser(sub)
    add_cache_parser(sub)
    add_log_parser(sub)
    add_sitl_parser(sub)

    p = sub.add_parser("all", help="run every study on its defaults (the main job)")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--quick", action="store_true", help="every study in its --quick form "
                   "(a few minutes: the end-to-end test)")
    p.set_defaults(func=_cmd_all)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``wievle`` console script."""
    args = build_parser().parse_args(argv)
    if args.debug:
        return args.func(args)
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return args.func(args)
        except USER_ERRORS as exc:
            print(f"wievle: error: {exc}", file=sys.stderr)
            return 2


def _show_warning(message: Warning | str, *_: Any, **__: Any) -> None:
    """A warning as one line on stderr (``--debug``: Python's form, with the source line)."""
    print(f"wievle: warning: {message}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
