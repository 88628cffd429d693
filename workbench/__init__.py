"""Code the scripts share (the top layer: matplotlib, stable-baselines3, imported on use).

Scripts in ``scripts/`` are entry points (argument parsing, files); what more than one of them
needs, or what tests and benchmarks use, lives here:

* :mod:`workbench.training`: algorithm lookup and literal parsing for ``train.py`` and
  ``evaluate.py``;
* :mod:`workbench.evaluation`: seeded policy rollouts, evaluation of runs, shipped policies
  and named conditions, and the result tables with intervals (``evaluate.py``,
  ``evaluate_robustness.py``, ``rl_results.py``);
* :mod:`workbench.model_rows`: the settled rod model against the solver as JSON rows (runs
  under either MuJoCo: ``python -m workbench.model_rows``);
* :mod:`workbench.report`: the report (``python -m workbench.report``): its typed section
  interface, the section registry, the runner and the one HTML writer (shared with
  ``calibrate.py``);
* :mod:`workbench.scipy_reference`: an independent scipy implementation of the equilibrium
  problem, for cross-checks (tests) and the solver benchmark.
"""
