"""Digitised H_stop(theta) data: a validated loader for the CSV files in `fits/`."""

import csv
import dataclasses
import os

import numpy as np

_REQUIRED = ("theta_deg", "H_stop")
_OPTIONAL = ("sigma_theta_deg", "sigma_H")


@dataclasses.dataclass(frozen=True)
class HstopData:
    """Measured (theta, H_stop) pairs. H_stop in grain diameters, angles in degrees.

    `sigma_theta_deg`, `sigma_H`: one-standard-deviation uncertainties, or None when the file
    gives none (a fit then scales its standard errors by the residual variance).
    """

    theta_deg: np.ndarray
    H_stop: np.ndarray
    sigma_theta_deg: np.ndarray | None = None
    sigma_H: np.ndarray | None = None
    name: str = "data"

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


def load_hstop_csv(path) -> HstopData:
    """Read a CSV with columns `theta_deg,H_stop` and optional `sigma_theta_deg`, `sigma_H`.

    Lines starting with `#` are comments. Every problem raises `ValueError` naming the file,
    the line and what is wrong: no header, a missing, unknown or repeated column, a
    non-numeric, empty or non-finite (nan, inf) cell, an angle outside (0, 90) degrees,
    H_stop <= 0, a sigma <= 0, a duplicate row, no data. Nothing is silently dropped.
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
    for col in _REQUIRED:
        if col not in header:
            raise ValueError(
                f"{path}, line {header_line}: missing column {col!r} (header {header})"
            )
    for col in header:
        if col not in _REQUIRED + _OPTIONAL:
            raise ValueError(
                f"{path}, line {header_line}: unknown column {col!r}; allowed: "
                f"{', '.join(_REQUIRED + _OPTIONAL)}"
            )
    if len(set(header)) != len(header):
        raise ValueError(f"{path}, line {header_line}: repeated column in {header}")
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
    theta = np.array(values["theta_deg"])
    H = np.array(values["H_stop"])
    _check_values(path, theta, H, lines)
    sig = {}
    for col in _OPTIONAL:
        if col in values:
            s = np.array(values[col])
            bad = ~(np.isfinite(s) & (s > 0))
            if bad.any():
                i = int(np.argmax(bad))
                what = "must be > 0" if np.isfinite(s[i]) else "is not a finite number"
                raise ValueError(f"{path}, line {lines[i]}: {col} = {float(s[i])!r} {what}")
            sig[col] = s
    return HstopData(theta, H, sig.get("sigma_theta_deg"), sig.get("sigma_H"), name=name)
