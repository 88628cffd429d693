"""Measured shapes of a concentric-tube robot: data model and file formats (paper Section 5.3).

A measurement set holds rows; each row is one actuation (base rotations and translations of all
tubes, solver conventions) and one or more measured 3D points of the robot in the **camera
frame**: the tip of tube ``k`` or a marked backbone point at arc length ``s``. Optionally it holds
registration points (e.g. checkerboard corners) with known robot-frame positions and their camera
measurements, for the initial base-frame estimate (Arun et al. 1987).

In memory everything is SI: rotations [rad], translations, arc lengths and positions [m].
Files carry their units explicitly; **a unit is required** (files without one are rejected).
Length units: ``m``, ``cm``, ``mm``, ``um``. Angle units: ``rad``, ``deg``.

Conventions (see :mod:`solver.tubes`): tubes innermost first (tube 0 = wire); ``rotations`` are
the base angles alpha_i, ``translations`` the base positions beta_i <= 0 relative to the exit
``s = 0``. The paper's input angle x (theta0 = alpha_2 - alpha_1 in the paper's numbering) is the
row ``rotations = [-x, 0]``. Arc length ``s`` of a marked point is measured from the exit; for
``s < 0`` the point lies on the straight, coaxial part behind the exit, ``(0, 0, s)`` in the robot
frame.

JSON format
-----------
::

    {
      "format": "cannula-measurements/1",
      "units": {"length": "mm", "angle": "deg"},
      "description": "free text (optional)",
      "metadata": {"...": "free-form, optional (e.g. the truth of a synthetic set)"},
      "registration": {                                  # optional
        "reference": [[x, y, z], ...],                   # robot frame, length unit
        "camera":    [[x, y, z], ...]                    # camera frame, same order
      },
      "rows": [
        {"config": "full",                               # optional path / configuration label
         "rotations": [-20, 0],                          # one per tube, angle unit
         "translations": [-208.5, -93.5],                # one per tube, length unit
         "units": {"length": "mm", "angle": "deg"},      # optional per-row override
         "points": [
           {"tip": 0, "xyz": [x, y, z]},                 # tip of tube 0 (index or tube name)
           {"tip": 1, "xyz": [x, y, z]},
           {"s": -50.0, "xyz": [x, y, z]}                # marked point at arc length s
         ]}
      ]
    }

``units`` must be given at the top level or in every row (error naming the row otherwise).

CSV format
----------
One line per measured point; lines starting with ``#`` are comments. The header names the
columns, **each numeric column with its unit in brackets**::

    row,config,rotation_0 [deg],rotation_1 [deg],translation_0 [mm],translation_1 [mm],
        point,tube,s [mm],x [mm],y [mm],z [mm]
    0,full,0,0,-208.5,-93.5,tip,0,,12.10,-40.20,300.50
    0,full,0,0,-208.5,-93.5,tip,1,,10.00,-38.10,297.20
    0,full,0,0,-208.5,-93.5,s,,-50,1.00,2.00,250.00

(the header is a single line in the file; it is wrapped here to fit).

* ``row``: actuation id; all lines with the same id form one row and must repeat the same
  actuation and config.
* ``rotation_K`` / ``translation_K``: one column per tube, K = 0 .. n-1.
* ``point``: ``tip`` (needs ``tube``: index or name) or ``s`` (needs the ``s`` column), or
  ``reg`` for a registration point: its camera measurement in ``x, y, z`` and its robot-frame
  position in the optional columns ``ref_x [u], ref_y [u], ref_z [u]`` (actuation columns empty).
* ``config`` is optional.

:func:`load_measurements` reads either format (by file suffix), :func:`save_measurements` writes
either; :func:`check_measurements` validates a set against a robot (actuation limits, tube
indices, arc lengths) and names the offending row.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import ActuationError, Robot, validate_actuation

__all__ = ["LENGTH_UNITS", "ANGLE_UNITS", "FORMAT", "MeasurementError", "PointSpec",
           "MeasuredPoint", "Measurement", "RegistrationPoints", "MeasurementSet",
           "load_measurements", "parse_measurements", "save_measurements", "check_measurements",
           "parse_point", "resolve_tube", "measurement_set"]

FORMAT = "cannula-measurements/1"

#: Length units accepted in files and their size [m].
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "um": 1e-6, "µm": 1e-6}
#: Angle units accepted in files and their size [rad].
ANGLE_UNITS: dict[str, float] = {"rad": 1.0, "deg": math.pi / 180.0}


class MeasurementError(ValueError):
    """A malformed measurement file or set; the message names the file, row/line and field."""


# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class PointSpec:
    """Which point of the robot was measured.

    Parameters
    ----------
    kind : {"tip", "s"}
        ``"tip"``: the tip of tube ``tube``; ``"s"``: the backbone point at arc length ``s``.
    tube : int or str, optional
        Tube index (0 = innermost) or tube name, for ``kind="tip"``.
    s : float, optional
        Arc length from the exit [m], for ``kind="s"``.
    """

    kind: str
    tube: int | str | None = None
    s: float | None = None

    def __post_init__(self) -> None:
        if self.kind == "tip":
            if self.tube is None or self.s is not None:
                raise MeasurementError("a 'tip' point needs a tube (index or name) and no s")
            if isinstance(self.tube, bool) or not isinstance(self.tube, int | str):
                raise MeasurementError(f"tube must be an index or a name, got {self.tube!r}")
            if isinstance(self.tube, int) and self.tube < 0:
                raise MeasurementError(f"tube index must be >= 0, got {self.tube}")
        elif self.kind == "s":
            if self.s is None or self.tube is not None:
                raise MeasurementError("an 's' point needs an arc length s [m] and no tube")
            if not math.isfinite(float(self.s)):
                raise MeasurementError(f"arc length s must be finite, got {self.s!r}")
            object.__setattr__(self, "s", float(self.s))
        else:
            raise MeasurementError(f"point kind must be 'tip' or 's', got {self.kind!r}")

    @property
    def label(self) -> str:
        """Short label, e.g. ``tip:0`` or ``s:-50.0mm``."""
        if self.kind == "tip":
            return f"tip:{self.tube}"
        return f"s:{float(self.s) * 1e3:.4g}mm"  # type: ignore[arg-type]


def parse_point(text: str) -> PointSpec:
    """A :class:`PointSpec` from ``"tip:K"``, ``"tip:NAME"`` or ``"s:VALUE"`` (VALUE in metres)."""
    kind, _, arg = str(text).partition(":")
    kind = kind.strip()
    arg = arg.strip()
    if kind == "tip" and arg:
        return PointSpec(kind="tip", tube=int(arg) if arg.lstrip("-").isdigit() else arg)
    if kind == "s" and arg:
        try:
            return PointSpec(kind="s", s=float(arg))
        except ValueError:
            pass
    raise MeasurementError(f"point must be 'tip:K', 'tip:NAME' or 's:VALUE' [m], got {text!r}")


@dataclass(frozen=True, kw_only=True, eq=False)
class MeasuredPoint:
    """One measured point: what (``spec``) and where (``position``, camera frame [m])."""

    spec: PointSpec
    position: NDArray[np.float64]

    def __post_init__(self) -> None:
        p = np.array(self.position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise MeasurementError(f"position must be 3 finite numbers [m], got {self.position!r}")
        p.setflags(write=False)
        object.__setattr__(self, "position", p)


@dataclass(frozen=True, kw_only=True, eq=False)
class Measurement:
    """One row: an actuation and the points measured there.

    Attributes
    ----------
    rotations : (n,) ndarray
        Base rotations alpha_i [rad], innermost first.
    translations : (n,) ndarray
        Base translations beta_i [m], innermost first.
    points : tuple of MeasuredPoint
    config : str
        Configuration / path label (rows of one config form one actuation history).
    where : str
        Location in the source file (``rows[3]``, ``line 12``) used in error messages.
    """

    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    points: tuple[MeasuredPoint, ...]
    config: str = ""
    where: str = ""

    def __post_init__(self) -> None:
        for name in ("rotations", "translations"):
            v = np.array(getattr(self, name), dtype=float).reshape(-1)
            if v.size == 0 or not np.all(np.isfinite(v)):
                raise MeasurementError(f"{self.where or 'row'}: {name} must be finite numbers, "
                                       f"got {getattr(self, name)!r}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if self.rotations.shape != self.translations.shape:
            raise MeasurementError(
                f"{self.where or 'row'}: {self.rotations.size} rotations but "
                f"{self.translations.size} translations (one of each per tube)")
        object.__setattr__(self, "points", tuple(self.points))
        if not self.points:
            raise MeasurementError(f"{self.where or 'row'}: no measured points")


@dataclass(frozen=True, kw_only=True, eq=False)
class RegistrationPoints:
    """Point pairs for the initial frame: known robot-frame positions and camera measurements.

    Attributes
    ----------
    reference : (k, 3) ndarray
        Robot-frame positions [m] (e.g. checkerboard corners).
    camera : (k, 3) ndarray
        Their measured camera-frame positions [m].
    """

    reference: NDArray[np.float64]
    camera: NDArray[np.float64]

    def __post_init__(self) -> None:
        ref = np.array(self.reference, dtype=float)
        cam = np.array(self.camera, dtype=float)
        if ref.ndim != 2 or ref.shape[1:] != (3,) or cam.shape != ref.shape:
            raise MeasurementError(f"registration: reference and camera must be matching (k, 3) "
                                   f"point lists, got {ref.shape} and {cam.shape}")
        if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(cam))):
            raise MeasurementError("registration: points must be finite")
        object.__setattr__(self, "reference", ref)
        object.__setattr__(self, "camera", cam)


@dataclass(frozen=True, kw_only=True, eq=False)
class MeasurementSet:
    """A set of measured rows (SI units in memory).

    Attributes
    ----------
    rows : tuple of Measurement
    registration : RegistrationPoints or None
    source : str
        File name (or other origin), used in error messages.
    description : str
    metadata : dict
        Free-form (e.g. the truth of a synthetic experiment); written back to JSON.
    """

    rows: tuple[Measurement, ...]
    registration: RegistrationPoints | None = None
    source: str = ""
    description: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        rows = tuple(self.rows)
        object.__setattr__(self, "rows", rows)
        if not rows:
            raise MeasurementError(f"{self.source or 'measurements'}: no rows")
        n = rows[0].rotations.size
        for r in rows:
            if r.rotations.size != n:
                raise MeasurementError(
                    f"{self._at(r)}: {r.rotations.size} tubes, but the first row has {n}")

    def _at(self, row: Measurement) -> str:
        return f"{self.source}: {row.where}" if self.source else row.where

    @property
    def n_tubes(self) -> int:
        """Number of tubes the actuations describe."""
        return int(self.rows[0].rotations.size)

    @property
    def n_points(self) -> int:
        """Total number of measured points."""
        return sum(len(r.points) for r in self.rows)

    @property
    def configs(self) -> tuple[str, ...]:
        """Configuration labels in order of first appearance."""
        return tuple(dict.fromkeys(r.config for r in self.rows))


# ---------------------------------------------------------------------------------------------
def _unit(value: Any, table: Mapping[str, float], what: str, where: str) -> float:
    if value is None or (isinstance(value, str) and not value.strip()):
        raise MeasurementError(f"{where}: missing {what} unit (one of {sorted(table)})")
    key = str(value).strip()
    if key not in table:
        raise MeasurementError(f"{where}: unknown {what} unit {value!r} (one of {sorted(table)})")
    return table[key]


def _numbers(value: Any, count: int | None, where: str) -> NDArray[np.float64]:
    if isinstance(value, str | bytes) or not isinstance(value, Sequence):
        raise MeasurementError(f"{where}: expected a list of numbers, got {value!r}")
    out = []
    for k, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise MeasurementError(f"{where}[{k}]: expected a number, got {v!r}")
        if not math.isfinite(float(v)):
            raise MeasurementError(f"{where}[{k}]: must be finite, got {v!r}")
        out.append(float(v))
    if count is not None and len(out) != count:
        raise MeasurementError(f"{where}: expected {count} numbers, got {len(out)}")
    if not out:
        raise MeasurementError(f"{where}: empty list")
    return np.array(out)


def _json_units(obj: Any, where: str) -> tuple[float, float]:
    if not isinstance(obj, Mapping):
        raise MeasurementError(f"{where}: units must be an object like "
                               '{"length": "mm", "angle": "deg"}')
    return (_unit(obj.get("length"), LENGTH_UNITS, "length", f"{where}.length"),
            _unit(obj.get("angle"), ANGLE_UNITS, "angle", f"{where}.angle"))


def _parse_json(text: str, source: str) -> MeasurementSet:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MeasurementError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(doc, Mapping):
        raise MeasurementError(f"{source}: the top level must be an object")
    fmt = doc.get("format", FORMAT)
    if fmt != FORMAT:
        raise MeasurementError(f"{source}: format {fmt!r} is not supported (expected {FORMAT!r})")
    top_units = None
    if "units" in doc:
        top_units = _json_units(doc["units"], f"{source}: units")
    rows_in = doc.get("rows")
    if not isinstance(rows_in, list) or not rows_in:
        raise MeasurementError(f"{source}: 'rows' must be a non-empty list")
    rows = []
    for k, row in enumerate(rows_in):
        where = f"rows[{k}]"
        at = f"{source}: {where}"
        if not isinstance(row, Mapping):
            raise MeasurementError(f"{at}: must be an object")
        unknown = set(row) - {"config", "rotations", "translations", "units", "points"}
        if unknown:
            raise MeasurementError(f"{at}: unknown field(s) {sorted(unknown)}")
        if "units" in row:
            lu, au = _json_units(row["units"], f"{at}.units")
        elif top_units is not None:
            lu, au = top_units
        else:
            raise MeasurementError(f"{at}: no units: give top-level 'units' or '{where}.units' "
                                   '(e.g. {"length": "mm", "angle": "deg"})')
        for fld in ("rotations", "translations", "points"):
            if fld not in row:
                raise MeasurementError(f"{at}: missing field '{fld}'")
        rot = _numbers(row["rotations"], None, f"{at}.rotations") * au
        tr = _numbers(row["translations"], None, f"{at}.translations") * lu
        pts_in = row["points"]
        if not isinstance(pts_in, list) or not pts_in:
            raise MeasurementError(f"{at}.points: must be a non-empty list")
        pts = []
        for j, p in enumerate(pts_in):
            pw = f"{at}.points[{j}]"
            if not isinstance(p, Mapping):
                raise MeasurementError(f"{pw}: must be an object")
            unknown = set(p) - {"tip", "s", "xyz"}
            if unknown:
                raise MeasurementError(f"{pw}: unknown field(s) {sorted(unknown)}")
            if "xyz" not in p:
                raise MeasurementError(f"{pw}: missing field 'xyz'")
            if ("tip" in p) == ("s" in p):
                raise MeasurementError(f"{pw}: give exactly one of 'tip' (tube index or name) "
                                       "and 's' (arc length)")
            xyz = _numbers(p["xyz"], 3, f"{pw}.xyz") * lu
            try:
                if "tip" in p:
                    tube = p["tip"]
                    if isinstance(tube, bool) or not isinstance(tube, int | str):
                        raise MeasurementError(f"tube must be an index or a name, got {tube!r}")
                    spec = PointSpec(kind="tip", tube=tube)
                else:
                    s = p["s"]
                    if isinstance(s, bool) or not isinstance(s, int | float):
                        raise MeasurementError(f"arc length must be a number, got {s!r}")
                    spec = PointSpec(kind="s", s=float(s) * lu)
            except MeasurementError as exc:
                raise MeasurementError(f"{pw}: {exc}") from None
            pts.append(MeasuredPoint(spec=spec, position=xyz))
        cfg = row.get("config", "")
        if not isinstance(cfg, str):
            raise MeasurementError(f"{at}.config: must be a string, got {cfg!r}")
        rows.append(Measurement(rotations=rot, translations=tr, points=tuple(pts), config=cfg,
                                where=where))
    reg = None
    if "registration" in doc:
        r = doc["registration"]
        at = f"{source}: registration"
        if not isinstance(r, Mapping) or "reference" not in r or "camera" not in r:
            raise MeasurementError(f"{at}: must be an object with 'reference' and 'camera'")
        if "units" in r:
            lu = _unit(r["units"].get("length") if isinstance(r["units"], Mapping) else None,
                       LENGTH_UNITS, "length", f"{at}.units.length")
        elif top_units is not None:
            lu = top_units[0]
        else:
            raise MeasurementError(f"{at}: no units: give top-level 'units' or "
                                   "'registration.units'")
        pairs = []
        for fld in ("reference", "camera"):
            pl = r[fld]
            if not isinstance(pl, list) or not pl:
                raise MeasurementError(f"{at}.{fld}: must be a non-empty list of [x, y, z]")
            pairs.append(np.array([_numbers(q, 3, f"{at}.{fld}[{j}]") for j, q in
                                   enumerate(pl)]) * lu)
        if pairs[0].shape != pairs[1].shape:
            raise MeasurementError(f"{at}: {len(pairs[0])} reference but {len(pairs[1])} camera "
                                   "points")
        reg = RegistrationPoints(reference=pairs[0], camera=pairs[1])
    meta = doc.get("metadata", {})
    if not isinstance(meta, Mapping):
        raise MeasurementError(f"{source}: metadata must be an object")
    return MeasurementSet(rows=tuple(rows), registration=reg, source=source,
                          description=str(doc.get("description", "")), metadata=dict(meta))


_HEADER = re.compile(r"^\s*([A-Za-z_][A-Za-z_0-9]*)\s*(?:\[\s*([^\]]*?)\s*\])?\s*$")
_NUMERIC = re.compile(r"^(rotation_\d+|translation_\d+|s|x|y|z|ref_x|ref_y|ref_z)$")


def _parse_csv(text: str, source: str) -> MeasurementSet:
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise MeasurementError(f"{source}: empty CSV (no header)")
    hline, header = lines[0]
    cols = next(csv.reader([header]))
    names: list[str] = []
    scale: dict[str, float] = {}
    for c in cols:
        m = _HEADER.match(c)
        if not m:
            raise MeasurementError(f"{source}: line {hline} (header): bad column {c!r}; use "
                                   "'name' or 'name [unit]'")
        name, unit = m.group(1), m.group(2)
        if name in names:
            raise MeasurementError(f"{source}: line {hline} (header): duplicate column {name!r}")
        names.append(name)
        if _NUMERIC.match(name):
            table = ANGLE_UNITS if name.startswith("rotation_") else LENGTH_UNITS
            kind = "angle" if name.startswith("rotation_") else "length"
            if unit is None or not unit:
                raise MeasurementError(
                    f"{source}: line {hline} (header): column {name!r} needs a {kind} unit, e.g. "
                    f"'{name} [{'deg' if kind == 'angle' else 'mm'}]' (one of {sorted(table)})")
            scale[name] = _unit(unit, table, kind, f"{source}: line {hline} (header), column "
                                f"{name!r}")
        elif unit is not None:
            raise MeasurementError(f"{source}: line {hline} (header): column {name!r} takes no "
                                   "unit")
        elif name not in ("row", "config", "point", "tube"):
            raise MeasurementError(f"{source}: line {hline} (header): unknown column {name!r}")
    for req in ("row", "point", "x", "y", "z"):
        if req not in names:
            raise MeasurementError(f"{source}: line {hline} (header): missing column {req!r}")
    n = sum(1 for c in names if c.startswith("rotation_"))
    for k in range(n):
        for pre in ("rotation_", "translation_"):
            if f"{pre}{k}" not in names:
                raise MeasurementError(f"{source}: line {hline} (header): missing column "
                                       f"'{pre}{k}' ({n} rotation columns found)")
    if n == 0 or sum(1 for c in names if c.startswith("translation_")) != n:
        raise MeasurementError(f"{source}: line {hline} (header): need columns rotation_0 .. "
                               "rotation_{n-1} and translation_0 .. translation_{n-1}")
    idx = {c: j for j, c in enumerate(names)}

    def num(vals: list[str], col: str, ln: int, required: bool = True) -> float | None:
        raw = vals[idx[col]].strip() if col in idx else ""
        if not raw:
            if required:
                raise MeasurementError(f"{source}: line {ln}, column {col!r}: missing value")
            return None
        try:
            v = float(raw)
        except ValueError:
            raise MeasurementError(f"{source}: line {ln}, column {col!r}: not a number: "
                                   f"{raw!r}") from None
        if not math.isfinite(v):
            raise MeasurementError(f"{source}: line {ln}, column {col!r}: must be finite")
        return v * scale[col]

    groups: dict[str, dict[str, Any]] = {}
    ref, cam = [], []
    for ln, text_line in lines[1:]:
        vals = next(csv.reader([text_line]))
        if len(vals) != len(names):
            raise MeasurementError(f"{source}: line {ln}: {len(vals)} fields, the header has "
                                   f"{len(names)}")
        point = vals[idx["point"]].strip()
        xyz = np.array([num(vals, c, ln) for c in ("x", "y", "z")], dtype=float)
        if point == "reg":
            for c in ("ref_x", "ref_y", "ref_z"):
                if c not in idx:
                    raise MeasurementError(f"{source}: line {ln}: a 'reg' point needs the "
                                           f"column '{c} [unit]'")
            ref.append([num(vals, c, ln) for c in ("ref_x", "ref_y", "ref_z")])
            cam.append(xyz)
            continue
        rid = vals[idx["row"]].strip()
        if not rid:
            raise MeasurementError(f"{source}: line {ln}, column 'row': missing value")
        rot = np.array([num(vals, f"rotation_{k}", ln) for k in range(n)], dtype=float)
        tr = np.array([num(vals, f"translation_{k}", ln) for k in range(n)], dtype=float)
        cfg = vals[idx["config"]].strip() if "config" in idx else ""
        try:
            if point == "tip":
                raw = vals[idx["tube"]].strip() if "tube" in idx else ""
                if not raw:
                    raise MeasurementError("column 'tube': a 'tip' point needs the tube index or "
                                           "name")
                spec = PointSpec(kind="tip", tube=int(raw) if raw.lstrip("-").isdigit() else raw)
            elif point == "s":
                if "s" not in idx:
                    raise MeasurementError("an 's' point needs the column 's [unit]'")
                spec = PointSpec(kind="s", s=num(vals, "s", ln))
            else:
                raise MeasurementError(f"column 'point': must be 'tip', 's' or 'reg', got "
                                       f"{point!r}")
        except MeasurementError as exc:
            msg = str(exc)
            if not msg.startswith(source):
                msg = f"{source}: line {ln}, {msg}"
            raise MeasurementError(msg) from None
        g = groups.get(rid)
        if g is None:
            groups[rid] = {"rot": rot, "tr": tr, "cfg": cfg, "line": ln,
                           "points": [MeasuredPoint(spec=spec, position=xyz)]}
        else:
            if not (np.allclose(g["rot"], rot, rtol=0, atol=1e-12)
                    and np.allclose(g["tr"], tr, rtol=0, atol=1e-12) and g["cfg"] == cfg):
                raise MeasurementError(
                    f"{source}: line {ln}: row {rid!r} was first given on line {g['line']} with "
                    "another actuation or config; every line of a row must repeat them")
            g["points"].append(MeasuredPoint(spec=spec, position=xyz))
    if not groups:
        raise MeasurementError(f"{source}: no measurement lines")
    rows = tuple(Measurement(rotations=g["rot"], translations=g["tr"], points=tuple(g["points"]),
                             config=g["cfg"], where=f"row {rid!r} (line {g['line']})")
                 for rid, g in groups.items())
    reg = None
    if ref:
        reg = RegistrationPoints(reference=np.array(ref, dtype=float), camera=np.array(cam))
    return MeasurementSet(rows=rows, registration=reg, source=source)


def load_measurements(path: str | Path) -> MeasurementSet:
    """Read a measurement file (``.json`` or ``.csv``; format in the module docstring).

    Raises
    ------
    MeasurementError
        Malformed content or missing units, naming the file, row/line and field.
    """
    path = Path(path)
    if not path.is_file():
        raise MeasurementError(f"{path}: no such measurement file")
    text = path.read_text(encoding="utf-8")
    suffix = path.suffix.lower()
    if suffix == ".json":
        return _parse_json(text, path.name)
    if suffix == ".csv":
        return _parse_csv(text, path.name)
    raise MeasurementError(f"{path}: unknown measurement file type {suffix!r} (use .json or .csv)")


def parse_measurements(text: str, fmt: str, source: str = "<string>") -> MeasurementSet:
    """Parse measurement text in format ``"json"`` or ``"csv"``."""
    if fmt == "json":
        return _parse_json(text, source)
    if fmt == "csv":
        return _parse_csv(text, source)
    raise MeasurementError(f"format must be 'json' or 'csv', got {fmt!r}")



def _fmt(v: float, digits: int = 12) -> str:
    return f"{v + 0.0:.{digits}g}"


def save_measurements(mset: MeasurementSet, path: str | Path, *, length_unit: str = "mm",
                      angle_unit: str = "deg") -> Path:
    """Write a measurement set as ``.json`` or ``.csv`` (by suffix) in the given units."""
    path = Path(path)
    lu = _unit(length_unit, LENGTH_UNITS, "length", "save_measurements")
    au = _unit(angle_unit, ANGLE_UNITS, "angle", "save_measurements")
    n = mset.n_tubes
    if path.suffix.lower() == ".json":
        rows = []
        for r in mset.rows:
            pts: list[dict[str, Any]] = []
            for p in r.points:
                d: dict[str, Any] = ({"tip": p.spec.tube} if p.spec.kind == "tip"
                                     else {"s": float(_fmt(p.spec.s / lu, 15))})  # type: ignore[operator]
                d["xyz"] = [float(_fmt(v / lu)) for v in p.position]
                pts.append(d)
            row: dict[str, Any] = {}
            if r.config:
                row["config"] = r.config
            row["rotations"] = [float(_fmt(v / au, 15)) for v in r.rotations]
            row["translations"] = [float(_fmt(v / lu, 15)) for v in r.translations]
            row["points"] = pts
            rows.append(row)
        doc: dict[str, Any] = {"format": FORMAT,
                               "units": {"length": length_unit, "angle": angle_unit}}
        if mset.description:
            doc["description"] = mset.description
        if mset.metadata:
            doc["metadata"] = mset.metadata
        if mset.registration is not None:
            doc["registration"] = {
                "reference": [[float(_fmt(v / lu, 15)) for v in q]
                              for q in mset.registration.reference],
                "camera": [[float(_fmt(v / lu)) for v in q]
                           for q in mset.registration.camera]}
        doc["rows"] = rows
        text = json.dumps(doc, indent=1)
        # one point / vector per line keeps the file readable
        text = re.sub(r"\[\s+([^\[\]{}]*?)\s+\]", lambda m: "[" + " ".join(m.group(1).split())
                      + "]", text)
        text = re.sub(r'\{\s+("(?:tip|s)": [^,{}\[\]]+),\s+("xyz": \[[^\]]*\])\s+\}',
                      r"{\1, \2}", text)
        path.write_text(text + "\n", encoding="utf-8")
        return path
    if path.suffix.lower() != ".csv":
        raise MeasurementError(f"{path}: unknown measurement file type (use .json or .csv)")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    header = (["row", "config"] + [f"rotation_{k} [{angle_unit}]" for k in range(n)]
              + [f"translation_{k} [{length_unit}]" for k in range(n)]
              + ["point", "tube", f"s [{length_unit}]", f"x [{length_unit}]",
                 f"y [{length_unit}]", f"z [{length_unit}]"])
    reg = mset.registration is not None
    if reg:
        header += [f"ref_{c} [{length_unit}]" for c in "xyz"]
    buf.write(f"# {FORMAT}")
    if mset.description:
        buf.write(f": {mset.description}")
    buf.write("\n")
    w.writerow(header)
    for k, r in enumerate(mset.rows):
        act = ([_fmt(v / au, 15) for v in r.rotations]
               + [_fmt(v / lu, 15) for v in r.translations])
        for p in r.points:
            if p.spec.kind == "tip":
                spec = ["tip", str(p.spec.tube), ""]
            else:
                spec = ["s", "", _fmt(p.spec.s / lu, 15)]  # type: ignore[operator]
            line = [str(k), r.config] + act + spec + [_fmt(v / lu) for v in p.position]
            w.writerow(line + ([""] * 3 if reg else []))
    if mset.registration is not None:
        for q, c in zip(mset.registration.reference, mset.registration.camera, strict=True):
            w.writerow(["", ""] + [""] * (2 * n) + ["reg", "", ""] + [_fmt(v / lu) for v in c]
                       + [_fmt(v / lu, 15) for v in q])
    path.write_text(buf.getvalue(), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------------
def resolve_tube(robot: Robot, tube: int | str, where: str) -> int:
    """Tube index of a :class:`PointSpec` tube reference (index or name)."""
    if isinstance(tube, int):
        if not 0 <= tube < robot.n:
            raise MeasurementError(f"{where}: tip of tube {tube}, but the robot has tubes 0 .. "
                                   f"{robot.n - 1}")
        return tube
    names = [t.name for t in robot.tubes]
    if tube not in names:
        raise MeasurementError(f"{where}: no tube named {tube!r} (tubes: {names})")
    return names.index(tube)



def check_measurements(mset: MeasurementSet, robot: Robot) -> None:
    """Validate a measurement set against a robot.

    Checks the number of tubes, every actuation (:func:`solver.validate_actuation`: bases behind
    the exit, nesting of bases and tips), tube references of tip points and the arc length of
    marked points (between the innermost base and the innermost tip at that row).

    Raises
    ------
    solver.ActuationError
        An actuation outside the robot's limits, naming the row.
    MeasurementError
        Anything else, naming the row and point.
    """
    src = f"{mset.source}: " if mset.source else ""
    if mset.n_tubes != robot.n:
        raise MeasurementError(f"{src}the measurements describe {mset.n_tubes} tubes but the "
                               f"robot has {robot.n}")
    for row in mset.rows:
        at = f"{src}{row.where}"
        try:
            a, b = validate_actuation(robot, row.rotations, row.translations)
        except ActuationError as exc:
            raise ActuationError(f"{at}: {exc}") from None
        tip0 = float(b[0] + robot.lengths[0])
        for j, p in enumerate(row.points):
            pw = f"{at}, point {j} ({p.spec.label})"
            if p.spec.kind == "tip":
                resolve_tube(robot, p.spec.tube, pw)  # type: ignore[arg-type]
            else:
                s = float(p.spec.s)  # type: ignore[arg-type]
                if s > tip0 + 1e-12 or s < float(b[0]) - 1e-12:
                    raise MeasurementError(
                        f"{pw}: arc length s = {s * 1e3:.6g} mm lies outside the robot at this "
                        f"actuation ([{b[0] * 1e3:.6g}, {tip0 * 1e3:.6g}] mm: innermost base to "
                        "innermost tip)")


def measurement_set(rows: Sequence[tuple[str, ArrayLike, ArrayLike, Sequence[tuple[PointSpec,
                                                                                   ArrayLike]]]],
                    **kwargs: Any) -> MeasurementSet:
    """Build a set from ``(config, rotations [rad], translations [m], [(spec, xyz [m]), ...])``."""
    out = []
    for k, (cfg, rot, tr, pts) in enumerate(rows):
        out.append(Measurement(rotations=np.asarray(rot, float), translations=np.asarray(tr, float),
                               points=tuple(MeasuredPoint(spec=s, position=np.asarray(x, float))
                                            for s, x in pts), config=cfg, where=f"rows[{k}]"))
    return MeasurementSet(rows=tuple(out), **kwargs)

