"""System identification of the WIEVLE from flight logs (``wievle identify``) and the design
of the experiment that makes it identifiable (``wievle excite``).

A package of its own, a design tool that fits a preset, not part of the vehicle model: it
sits beside ``studies/`` and ``tuning/``, above the harness (``wievle excite`` flies its
candidate experiments through ``wievle_ocp.simulate`` and the executor) and so above
``models/``, ``controllers/`` and ``estimation/`` (the vehicle model, the sensor specs that
weigh the measurements), below the CLI; it imports neither ``studies/`` nor ``tuning/``
(the import contract in pyproject.toml, docs/design.md).

- :mod:`wievle_ocp.identification.model`: the equations of motion with chosen parameters as CasADi
  symbols;
- :mod:`wievle_ocp.identification.flight_log`: the cleaned log every reader returns, its error;
- :mod:`wievle_ocp.identification.logs`: reading (CSV/NPZ, and the dispatch of every
  format), segments, measurement noise;
- :mod:`wievle_ocp.identification.vehicle_log`: a vehicle's ``.tlog`` / ``.BIN`` through
  :mod:`wievle_ocp.vehicle_logs`, its usable stretches, the thrusters mapped to its motors;
- :mod:`wievle_ocp.identification.tlog`: a simulated run written as a MAVLink ``.tlog``
  (``wievle sim --tlog``);
- :mod:`wievle_ocp.identification.estimate`: multiple-shooting least squares on IPOPT, Fisher
  information, identifiability, replay;
- :mod:`wievle_ocp.identification.excite`: experiment design (``wievle excite``), a D-optimal
  closed-loop multisine;
- :mod:`wievle_ocp.identification.command`: the commands and their report files.
"""
