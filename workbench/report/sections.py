"""The report's sections, in page order: ``(key, title, function, needs_mujoco)``.

Adding a section is one line here: a module that exposes ``section(ctx: ReportContext) ->
SectionResult`` is registered as, for example,
``Section("loads", "Under load", _lazy("workbench.report.loads"), True)``. ``_lazy`` imports
the module only when the section runs, so ``--only`` of a cheap section never pays for the
imports of the others. ``needs_mujoco`` sections are skipped with ``--no-mujoco`` (the page
says so).

"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass

from workbench.report.core import ReportContext, SectionResult

SectionFn = Callable[[ReportContext], SectionResult]


@dataclass(frozen=True, kw_only=True)
class Section:
    """One registry entry.

    Attributes
    ----------
    key : str
        ``--only KEY``; also the HTML id of the section.
    title : str
        Shown when the section is skipped or fails (the section's own title otherwise).
    fn : callable
        ``fn(ctx) -> SectionResult``.
    needs_mujoco : bool
        Skipped with ``--no-mujoco``.
    """

    key: str
    title: str
    fn: SectionFn
    needs_mujoco: bool

    def __post_init__(self) -> None:
        if not self.key.replace("_", "").isalnum() or self.key != self.key.lower():
            raise ValueError(f"Section.key must be lower-case letters, digits and '_', got "
                             f"{self.key!r}")


def _lazy(module: str, attr: str = "section") -> SectionFn:
    """``module.attr`` imported on first call."""
    def fn(ctx: ReportContext) -> SectionResult:
        return getattr(importlib.import_module(module), attr)(ctx)

    fn.__name__ = f"{module}.{attr}"
    return fn


_MJ, _PAPER = "workbench.report.mujoco", "workbench.report.paper"

SECTIONS: tuple[Section, ...] = (
    Section(key="shapes", title="MuJoCo vs solver: shapes", fn=_lazy(_MJ, "shapes"),
            needs_mujoco=True),
    Section(key="compare", title="Solver vs flex vs cable", fn=_lazy(_MJ, "compare"),
            needs_mujoco=True),
    Section(key="telescoping", title="Telescoping sweep", fn=_lazy(_MJ, "telescoping"),
            needs_mujoco=True),
    Section(key="convergence", title="MuJoCo convergence and cost",
            fn=_lazy(_MJ, "convergence"), needs_mujoco=True),
    Section(key="hysteresis", title="Snapping and hysteresis", fn=_lazy(_PAPER, "hysteresis"),
            needs_mujoco=False),
    Section(key="snapping", title="Snapping in MuJoCo", fn=_lazy(_MJ, "snapping"),
            needs_mujoco=True),
    Section(key="table2_inputs", title="MuJoCo on the Table 2 inputs",
            fn=_lazy(_MJ, "table2_inputs"), needs_mujoco=True),
    Section(key="paper_fig3_5", title="Paper Fig. 3-5", fn=_lazy(_PAPER, "fig3_4_5"),
            needs_mujoco=False),
    Section(key="paper_fig6", title="Paper Fig. 6", fn=_lazy(_PAPER, "fig6"),
            needs_mujoco=False),
    Section(key="paper_section5", title="Paper Section 5", fn=_lazy(_PAPER, "section5"),
            needs_mujoco=False),
    Section(key="paper_fig13", title="Paper Fig. 13", fn=_lazy(_PAPER, "fig13"),
            needs_mujoco=False),
    Section(key="loads", title="Under load", fn=_lazy("workbench.report.loads"),
            needs_mujoco=False),
    Section(key="workspace", title="Workspace", fn=_lazy("workbench.report.workspace"),
            needs_mujoco=False),
    Section(key="dynamics", title="Dynamics", fn=_lazy("workbench.report.dynamics"),
            needs_mujoco=True),
    Section(key="renders", title="MuJoCo renders", fn=_lazy("workbench.report.renders"),
            needs_mujoco=True),
)

KEYS: tuple[str, ...] = tuple(s.key for s in SECTIONS)
assert len(set(KEYS)) == len(KEYS), KEYS


def select(only: str | None) -> tuple[Section, ...]:
    """The sections named in ``only`` ("KEY[,KEY]"), in page order; all when None.

    Raises
    ------
    ValueError
        An unknown key (the message lists the known ones).
    """
    if not only:
        return SECTIONS
    want = [k.strip() for k in only.split(",") if k.strip()]
    unknown = [k for k in want if k not in KEYS]
    if unknown or not want:
        raise ValueError(f"--only: unknown section {', '.join(unknown) or repr(only)}; "
                         f"choose from {', '.join(KEYS)}")
    return tuple(s for s in SECTIONS if s.key in want)
