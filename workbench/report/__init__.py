"""The report (main job, ``python -m workbench.report``; ``scripts/report.py`` is its entry).

* :mod:`workbench.report.core`: the typed context every section gets and the result it returns
  (figures, tables, numbers, pass/fail checks);
* :mod:`workbench.report.sections`: the registry, in page order (``--only KEY``);
* :mod:`workbench.report.runner`: argument parsing, timing and progress, ``numbers.json``, the
  page;
* :mod:`workbench.report.html`: the one HTML writer (the calibration report uses it too);
* :mod:`workbench.report.overview`: introduction, robot table, summary, footer;
* :mod:`workbench.report.style`: the colours of solver / flex / cable and the axis helpers;
* sections: :mod:`workbench.report.paper` (solver only), :mod:`workbench.report.mujoco`, with
  :mod:`workbench.report.sim` (shared MuJoCo helpers and the per-run cache of slow runs).
"""

from workbench.report.core import Check, Figure, ReportContext, SectionResult, Table

__all__ = ["Check", "Figure", "ReportContext", "SectionResult", "Table"]
