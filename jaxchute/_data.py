"""Digitised H_stop(theta) data: a validated loader for the CSV files in `fits/`."""

import csv
import dataclasses
import os
import re

import numpy as np

_REQUIRED = ("theta_deg", "H_stop")
_OPTIONAL = ("sigma_theta_deg", "sigma_H")
_MM = ("H_stop_mm", "sigma_H_mm", "grain_diameter_mm")  # thicknesses in millimetres
_DIAMETER_LINE = re.compile(r"#\s*grain_diameter_mm\s*[:=]\s*(\S+)\s*$")


@dataclasses.dataclass(frozen=True)
class HstopData:
    """Measured (theta, H_stop) pairs. H_stop in grain diameters, angles in degrees.

    `sigma_theta_deg`, `sigma_H`: one-standard-deviation uncertainties, or None when the file
    gives none (a fit then scales its standard errors by the residual variance).
    `grain_diameter_mm`: the grain diameter (per point) that H_stop and sigma_H were divided
    by, when the file gave them in millimetres; None when it gave grain diameters.
    """

    theta_deg: np.ndarray
    H_stop: np.ndarray
    sigma_theta_deg: np.ndarray | None = None
    sigma_H: np.ndarray | None = None
    name: str = "data"
    grain_diameter_mm: np.ndarray | None = None

    def __post_init__(self):
        theta = np.asarray(self.theta_deg, dtype=float).ravel()
        H = np.asarray(self.H_stop, dtype=float).ravel()
        if theta.shape != H.shape or theta.size == 0:
            raise ValueError(
                f"HstopData {self.name!r}: theta_deg and H_stop must be non-empty and of one "
                f"length, got {theta.size} and {H.size}"
            )
        object.__setattr__(self, "theta_deg", theta)
        object.__setattr__(self, "H_stop", H)
        _check_values(self.name, theta, H, lines=None)
        for field in _OPTIONAL:
            s = getattr(self, field)
            if s is not None:
                s = np.broadcast_to(np.asarray(s, dtype=float), theta.shape).copy()
                bad = ~(np.isfinite(s) & (s > 0))
                if bad.any():
                    i = int(np.argmax(bad))
                    raise ValueError(
                        f"HstopData {self.name!r}: {field}[{i}] = {float(s[i])!r} must be > 0"
                    )
                object.__setattr__(self, field, s)

    def __len__(self):
        return self.theta_deg.size


def _check_values(name, theta, H, lines):
    where = (lambda i: f"line {lines[i]}") if lines is not None else (lambda i: f"row {i}")
    for i, (t, h) in enumerate(zip(theta, H)):
        for col, x in (("theta_deg", t), ("H_stop", h)):
            if not np.isfinite(x):
                raise ValueError(
                    f"{name}, {where(i)}: {col} = {float(x)!r} is not a finite number"
                )
        if not 0 < t < 90:
            raise ValueError(
                f"{name}, {where(i)}: theta_deg = {float(t)!r} is outside (0, 90) degrees"
            )
        if not h > 0:
            raise ValueError(
                f"{name}, {where(i)}: H_stop = {float(h)!r} must be > 0 (grain diameters)"
            )
    seen = {}
    for i, (t, h) in enumerate(zip(theta, H)):
        key = (float(t), float(h))
        if key in seen:
            raise ValueError(
                f"{name}, {where(i)}: duplicate row (theta_deg = {float(t)!r}, "
                f"H_stop = {float(h)!r}), first at {where(seen[key])}"
            )
        seen[key] = i


def load_hstop_csv(
    path: str | os.PathLike, grain_diameter_mm: float | int | None = None
) -> HstopData:
    """Read a CSV with columns `theta_deg,H_stop` and optional `sigma_theta_deg`, `sigma_H`
    (H_stop in grain diameters), or with `H_stop_mm` (and `sigma_H_mm`) in millimetres.

    Millimetres are divided by the grain diameter, given by exactly one of: the argument
    `grain_diameter_mm`, a comment line `# grain_diameter_mm: 0.5`, or a column
    `grain_diameter_mm` (one per point, for data of several bead sizes). The result says so
    (`HstopData.grain_diameter_mm`, and the fit report).

    Lines starting with `#` are comments. Every problem raises `ValueError` naming the file,
    the line and what is wrong: no header, a missing, unknown or repeated column, a
    non-numeric, empty or non-finite (nan, inf) cell, an angle outside (0, 90) degrees,
    H_stop <= 0, a sigma <= 0, a duplicate row, no data; for millimetres also both units at
    once, no grain diameter or more than one, a diameter <= 0. Nothing is silently dropped.
    """
    path = os.fspath(path)
    name = os.path.basename(path)
    try:
        with open(path, newline="") as f:
            text = f.read()
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from e
    rows = [
        (n, r)
        for n, r in enumerate(csv.reader(text.splitlines()), start=1)
        if r and not r[0].lstrip().startswith("#") and any(c.strip() for c in r)
    ]
    if not rows:
        raise ValueError(f"{path}: no header line (need columns {', '.join(_REQUIRED)})")
    header_line, header = rows[0]
    header = [c.strip() for c in header]
    mm = "H_stop_mm" in header
    _check_header(path, header_line, header, mm)
    values = {col: [] for col in header}
    lines = []
    for n, r in rows[1:]:
        if len(r) != len(header):
            raise ValueError(f"{path}, line {n}: {len(r)} cells, expected {len(header)}")
        for col, cell in zip(header, r):
            try:
                values[col].append(float(cell))
            except ValueError:
                raise ValueError(f"{path}, line {n}: {col} = {cell.strip()!r} is not a number")
        lines.append(n)
    if not lines:
        raise ValueError(f"{path}: no data rows")
    d = _diameter(path, text, values, lines, grain_diameter_mm) if mm else None
    if not mm and grain_diameter_mm is not None:
        raise ValueError(
            f"{path}: grain_diameter_mm = {grain_diameter_mm!r} given, but H_stop is in grain "
            "diameters (column H_stop); give H_stop_mm for millimetres"
        )
    theta = np.array(values["theta_deg"])
    H = np.array(values["H_stop_mm"]) / d if mm else np.array(values["H_stop"])
    _check_values(path, theta, H, lines)
    sig = {}
    for col in _OPTIONAL + ("sigma_H_mm",):
        if col in values:
            s = np.array(values[col])
            bad = ~(np.isfinite(s) & (s > 0))
            if bad.any():
                i = int(np.argmax(bad))
                what = "must be > 0" if np.isfinite(s[i]) else "is not a finite number"
                raise ValueError(f"{path}, line {lines[i]}: {col} = {float(s[i])!r} {what}")
            sig[col] = s
    sigma_H = sig["sigma_H_mm"] / d if "sigma_H_mm" in sig else sig.get("sigma_H")
    return HstopData(theta, H, sig.get("sigma_theta_deg"), sigma_H, name=name, grain_diameter_mm=d)


def _check_header(path, line, header, mm):
    at = f"{path}, line {line}"
    allowed = ("theta_deg", "sigma_theta_deg") + (_MM if mm else _REQUIRED[1:] + _OPTIONAL[1:])
    for col in ("theta_deg", "H_stop_mm" if mm else "H_stop"):
        if col not in header:
            raise ValueError(f"{at}: missing column {col!r} (header {header})")
    if mm and "H_stop" in header:
        raise ValueError(f"{at}: both H_stop (grain diameters) and H_stop_mm: give one")
    for col in header:
        if col not in allowed:
            units = "with H_stop_mm" if mm else "with H_stop"
            raise ValueError(
                f"{at}: unknown column {col!r}; allowed {units}: {', '.join(allowed)}"
            )
    if len(set(header)) != len(header):
        raise ValueError(f"{at}: repeated column in {header}")


def _diameter(path, text, values, lines, argument):
    """The grain diameter in mm per point, from exactly one of its three sources."""
    found = []
    if argument is not None:
        found.append(("the argument grain_diameter_mm", None, float(argument)))
    for n, line in enumerate(text.splitlines(), start=1):
        m = _DIAMETER_LINE.match(line.strip())
        if m:
            try:
                found.append((f"line {n}", n, float(m.group(1))))
            except ValueError:
                raise ValueError(
                    f"{path}, line {n}: grain_diameter_mm = {m.group(1)!r} is not a number"
                ) from None
    if "grain_diameter_mm" in values:
        found.append(("the column grain_diameter_mm", None, None))
    if not found:
        raise ValueError(
            f"{path}: H_stop_mm needs the grain diameter: a line '# grain_diameter_mm: "
            "<value>', a column grain_diameter_mm, or load_hstop_csv(..., grain_diameter_mm=)"
        )
    if len(found) > 1:
        raise ValueError(
            f"{path}: the grain diameter is given {len(found)} times "
            f"({', '.join(w for w, _, _ in found)}): give it once"
        )
    where, line, value = found[0]
    d = np.array(values["grain_diameter_mm"]) if value is None else np.full(len(lines), value)
    bad = ~(np.isfinite(d) & (d > 0))
    if bad.any():
        i = int(np.argmax(bad))
        at = f"line {lines[i]}" if value is None else (f"line {line}" if line else where)
        raise ValueError(f"{path}, {at}: grain_diameter_mm = {float(d[i])!r} must be > 0")
    return d
