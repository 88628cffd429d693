"""The report's building blocks: a typed context in, a typed section out.

Every section of the report is a function ``section(ctx: ReportContext) -> SectionResult``
registered under a short key (``--only KEY`` runs it alone). Sections write their figures into
``ctx.out`` and return what the page shows: figures with captions, tables with units, numbers
for ``numbers.json`` and pass/fail checks against stated tolerances. The page itself is written
by one HTML writer (:mod:`workbench.report.html`), shared with the calibration report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from solver.presets import Preset

__all__ = ["Check", "Figure", "ReportContext", "SectionResult", "Table"]


@dataclass(frozen=True, kw_only=True)
class ReportContext:
    """What every section may use.

    Attributes
    ----------
    out : Path
        Output folder (exists); figures are written here, referenced by file name.
    preset : Preset
        The robot of this report (a bundled preset or ``--robot-file``) with its actuation
        defaults. A section that shows a fixed reference robot instead says so and why in
        ``SectionResult.robot_note``.
    robot_name : str
        Name shown on the page.
    quick : bool
        Coarser sweeps (``--quick``).
    backend : str or None
        MuJoCo backend for the model comparisons ("flex" on MuJoCo 4, "cable" on 3.x); None
        when MuJoCo is not used (``--no-mujoco``).
    segments : int
        MuJoCo segments per tube for shape comparisons, >= 10.
    compare_segments : int
        Segments per tube of the solver vs flex vs cable rows, >= 10.
    snap_segments : int
        Segments per tube of the slow snapping sweep, >= 10.
    cable_python : str or None
        A Python with mujoco==3.17.0 for the cable backend's rows, or None to skip them.
    """

    out: Path
    preset: Preset
    robot_name: str
    quick: bool = False
    backend: str | None = None
    segments: int = 40
    compare_segments: int = 20
    snap_segments: int = 20
    cable_python: str | None = None

    def __post_init__(self) -> None:
        for name in ("segments", "compare_segments", "snap_segments"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 10:
                raise ValueError(f"ReportContext.{name} must be an int >= 10, got {v!r}")
        if self.backend not in (None, "flex", "cable"):
            raise ValueError(f"ReportContext.backend must be 'flex', 'cable' or None, "
                             f"got {self.backend!r}")

    @property
    def use_mujoco(self) -> bool:
        return self.backend is not None


@dataclass(frozen=True, kw_only=True)
class Figure:
    """A figure (PNG or GIF) in the output folder with the caption shown under it.

    The caption says what is shown: the robot, the actuation, and what the marks mean.
    """

    file: str
    caption: str

    def __post_init__(self) -> None:
        if not self.file or "/" in self.file:
            raise ValueError(f"Figure.file must be a bare file name in the output folder, "
                             f"got {self.file!r}")
        if not self.caption.strip():
            raise ValueError(f"Figure.caption of {self.file!r} must not be empty")


@dataclass(frozen=True, kw_only=True)
class Table:
    """A table: column headers carry the units, e.g. ``"tip error [mm]"``; cells are
    already-rounded strings."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""

    def __post_init__(self) -> None:
        for i, row in enumerate(self.rows):
            if len(row) != len(self.header):
                raise ValueError(f"Table row {i} has {len(row)} cells, the header "
                                 f"{len(self.header)}")


@dataclass(frozen=True, kw_only=True)
class Check:
    """A pass/fail statement of a section: ``value <= tolerance`` (or ``>=`` with
    ``at_least=True``), both in ``unit``.

    Attributes
    ----------
    name : str
        What is checked, e.g. "flex vs solver tip error, Table 1 pair, 40 segments".
    value : float
        The measured figure (NaN if it could not be measured: the check fails).
    tolerance : float
        The stated bound.
    unit : str
        Unit of value and tolerance, e.g. "mm", "deg", "%".
    why : str
        Where the tolerance comes from (physics, discretisation, the paper).
    at_least : bool
        True when the value must reach the tolerance from above (a rate, a count).
    """

    name: str
    value: float
    tolerance: float
    unit: str
    why: str = ""
    at_least: bool = False

    @property
    def passed(self) -> bool:
        if not math.isfinite(self.value):
            return False
        return self.value >= self.tolerance if self.at_least else self.value <= self.tolerance


@dataclass(frozen=True, kw_only=True)
class SectionResult:
    """One section of the page.

    Attributes
    ----------
    key : str
        Registry key (``--only KEY``).
    title : str
    purpose : str
        One sentence: what this section checks or shows.
    figures, tables, checks : tuples of Figure, Table, Check
    text : str
        Further paragraphs (plain text; blank lines separate paragraphs).
    robot_note : str
        Empty when the section uses ``ctx.preset``; otherwise which fixed reference robot it
        uses and why (for example the paper's own figures).
    numbers : dict
        Every number of the section for ``numbers.json`` (JSON-able after numpy conversion).
    elapsed_s : float
        Wall time of the section [s] (filled in by the runner).
    """

    key: str
    title: str
    purpose: str
    figures: tuple[Figure, ...] = ()
    tables: tuple[Table, ...] = ()
    checks: tuple[Check, ...] = ()
    text: str = ""
    robot_note: str = ""
    numbers: dict[str, Any] = field(default_factory=dict)
    elapsed_s: float = 0.0

    @property
    def passed(self) -> bool | None:
        """True if every check passed, False if one failed, None without checks."""
        if not self.checks:
            return None
        return all(c.passed for c in self.checks)
