"""The report (main job): sections, their typed context and result, and the page writer.

See :mod:`workbench.report.core` for the types every section uses.
"""

from workbench.report.core import Check, Figure, ReportContext, SectionResult, Table

__all__ = ["Check", "Figure", "ReportContext", "SectionResult", "Table"]
