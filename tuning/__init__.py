"""Automatic tuning of the controllers' gains and weights (``wievle tune``).

A package of its own, like ``identification/``: a design tool above ``controllers/`` and
the harness ``wievle_ocp/`` (it flies scenarios through the harness and the executor and
writes files the controllers read), below the CLI. ``studies/`` holds studies that compare
controllers as shipped; tuning changes them and writes new tuning files, so it is not one
of them, and it imports neither ``studies/`` nor ``identification/`` (the off-nominal draws
it shares with the control study are ``wievle_ocp.scenario_draws``; the import contract in
pyproject.toml, docs/design.md).

- :mod:`wievle_ocp.tuning.space`: what is tuned per controller (the knobs, their ranges around the
  shipped values) and the gains / MPC settings TOML written from a candidate;
- :mod:`wievle_ocp.tuning.cost`: the stated cost of a run and of a scenario set, the scenario sets;
- :mod:`wievle_ocp.tuning.command`: the optimiser, the validation, the report and the command.
"""
