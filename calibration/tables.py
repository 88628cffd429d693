"""Markdown tables of calibration results (the layout of the paper's Tables 3-5)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from solver.units import DEG

from .fit import CalibrationResult
from .measurements import MeasurementSet
from .parameters import PAPER_TABLE3, PAPER_TABLE4, PAPER_TABLE5, StiffnessParameters
from .registration import RigidTransform

__all__ = ["parameter_table", "error_table", "frame_table", "report_markdown"]

# ---------------------------------------------------------------------------------------------
def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def parameter_table(results: Mapping[str, CalibrationResult],
                    truth: StiffnessParameters | None = None, paper: bool = False) -> str:
    """Markdown Table 3: nominal, bounds and calibrated value (+- standard error, bound flag) of
    each parameter per model (and the truth of a synthetic experiment)."""
    first = next(iter(results.values()))
    header = ["Parameter", "Meaning", "Nominal", "Bounds"] + [f"Calibrated ({m})"
                                                              for m in results]
    if truth is not None:
        header.append("True")
    if paper and len(first.parameters) == 3:
        header.append("Paper (Table 3)")
    tv = truth.vector() if truth is not None else None
    rows = []
    for k, p in enumerate(first.parameters):
        row = [p.name, p.description, f"{p.nominal:.3f}", f"[{p.lower:.3f}, {p.upper:.3f}]"]
        for res in results.values():
            q = res.parameters[k]
            if not q.fitted:
                row.append(f"{q.value:.3f} ({q.note})")
                continue
            cell = f"{q.value:.3f} ± {q.std:.3f}"
            if q.at_bound:
                cell += f" (on {q.at_bound} bound)"
            row.append(cell)
        if tv is not None:
            row.append(f"{tv[k]:.3f}")
        if paper and len(first.parameters) == 3:
            row.append(f"{PAPER_TABLE3['calibrated'][k]:.3f}")
        rows.append(row)
    return _md(header, rows)


def error_table(results: Mapping[str, CalibrationResult], which: str = "after",
                paper: bool = False) -> str:
    """Markdown Table 4 (``which="before"``: nominal parameters, initial frame) or Table 5
    (``"after"``: calibrated): mean and maximum tip error [mm] per model."""
    if which not in ("before", "after"):
        raise ValueError("which must be 'before' or 'after'")
    ref = PAPER_TABLE4 if which == "before" else PAPER_TABLE5
    names = {"bending": "Bending only model", "transmission": "Transmissional torsion model",
             "torsion": "Model of Section 4 (torsion)"}
    header = ["Model", "Mean tip error (mm)", "Maximum tip error (mm)", "Mean all points (mm)",
              "n tips"]
    if paper:
        header.append("Paper mean / max (mm)")
    rows = []
    for m, res in results.items():
        st = res.tip_before if which == "before" else res.tip_after
        allp = res.points_before if which == "before" else res.points_after
        row = [names.get(m, m), f"{st.mean * 1e3:.2f}", f"{st.max * 1e3:.2f}",
               f"{allp.mean * 1e3:.2f}", str(st.count)]
        if paper:
            row.append("{:.1f} / {:.1f}".format(*ref[m]) if m in ref else "")
        rows.append(row)
    return _md(header, rows)


def frame_table(results: Mapping[str, CalibrationResult],
                truth: RigidTransform | None = None) -> str:
    """Markdown table of the base-frame change during calibration (and its error from the
    truth of a synthetic experiment)."""
    header = ["Model", "Frame moved (mm)", "Euler X-Y-Z change (deg)"]
    if truth is not None:
        header += ["Position error vs truth (mm)", "Rotation error vs truth (deg)"]
    rows = []
    for m, res in results.items():
        dt, eul = res.frame_change
        row = [m, f"{dt * 1e3:.2f}", ", ".join(f"{v / DEG:.2f}" for v in eul)]
        if truth is not None:
            dp = np.linalg.norm(res.frame.translation - truth.translation) * 1e3
            ang = np.linalg.norm(RigidTransform(rotation=truth.rotation.T @ res.frame.rotation,
                                                translation=np.zeros(3)).rotvec) / DEG
            row += [f"{dp:.3f}", f"{ang:.3f}"]
        rows.append(row)
    return _md(header, rows)


def report_markdown(results: Mapping[str, CalibrationResult], measurements: MeasurementSet,
                    *, title: str = "Calibration report",
                    truth: tuple[StiffnessParameters, RigidTransform] | None = None,
                    images: Sequence[str] = (), paper: bool = False,
                    extra: str = "") -> str:
    """A markdown report: data summary, Tables 3-5 and the frame change."""
    first = next(iter(results.values()))
    lines = [f"# {title}", ""]
    lines.append(f"Measurements: `{measurements.source}`: {len(measurements.rows)} actuations in "
                 f"{len(measurements.configs)} configuration(s) ({', '.join(measurements.configs)}"
                 f"), {measurements.n_points} points"
                 + (f", {len(measurements.registration.reference)} registration points"
                    if measurements.registration is not None else "") + ".")
    if measurements.description:
        lines.append(f"Description: {measurements.description}.")
    lines += ["", f"Bounds: {first.parameters[0].lower:.3f}..{first.parameters[0].upper:.3f} "
              "for the Poisson ratios; see the table for the others. Fit: bounded least squares "
              "(scipy trf) of the camera-frame point residuals, six nuisance parameters of the "
              "base frame initialised by Arun registration.", ""]
    lines += ["## Calibrated parameters (Table 3)", "",
              parameter_table(results, truth[0] if truth else None, paper=paper), ""]
    lines += ["## Tip errors with nominal parameters and the initial frame (Table 4)", "",
              error_table(results, "before", paper=paper), ""]
    lines += ["## Tip errors after calibration (Table 5)", "",
              error_table(results, "after", paper=paper), ""]
    lines += ["## Base frame", "", frame_table(results, truth[1] if truth else None), ""]
    lines += ["## Fit details", ""]
    det = [[m, str(r.success), r.message, str(r.nfev), f"{r.sigma * 1e3:.3f}",
            f"{r.seconds:.1f}", "; ".join(r.warnings) or "-"] for m, r in results.items()]
    lines += [_md(["Model", "Converged", "Message", "Evaluations", "Noise estimate (mm)",
                   "Time (s)", "Warnings"], det), ""]
    for img in images:
        lines += [f"![{img}]({img})", ""]
    if extra:
        lines += [extra, ""]
    return "\n".join(lines)


