"""Hatching events detected from a run's history (written to summary.json ``events``).

* ``bulging_onset``: the escaped fraction (see ``Observables.escaped_fraction``) first exceeds 1 %
* ``separation_onset``: the zona's contact fraction (of its interface area in contact with the
  blastocyst) first falls below 95 % of its maximum so far: the blastocyst leaves the zona's inner
  surface.  (While it bulges through the opening it stays in contact with the whole zona; only the
  blastocyst's own contact fraction falls then.)
* ``limit_point``: the p-V curve's slope dp/d(V/V0) first falls below 1 % of its first positive value
  with the pressure within 10 % of its maximum so far (under the rising pressure this is where the
  volume runs away; under a driven volume it is the pressure maximum itself, not the inertial dip
  where a driven volume starts to move)
* ``stiffening_onset``: the first stress point of the blastocyst beyond eps_s
* ``half_escaped``: the escaped fraction first reaches 50 % (the hatching time of the sweeps:
  reached even when the calculation ends before the escape is complete)
* ``nearly_escaped``: the escaped fraction first reaches 90 % ("hatching essentially complete")
* ``escape_complete``: no contact left and an escaped fraction of at least 90 %
* ``bifurcation``: the lowest eigenvalue of the quasi-static tangent (``numerics.stability_every``,
  schemes/stability.py) first at or below 0 after a positive one: a limit point or a bifurcation of the
  path; with the mean membrane stress sigma/E_i^a of the row [Eq. 14] and where the mode lives (its largest
  amplitude's body, reference polar angle and radius; its spread: ~1 global, small localised)
* ``termination``: the last accepted step
"""

from __future__ import annotations

import math

BULGING_FRACTION = 0.01
SEPARATION_DROP = 0.95
LIMIT_SLOPE = 0.01
LIMIT_NEAR_TOP = 0.9  #: a limit point has the pressure at least this fraction of its maximum so far
HALF_ESCAPED_FRACTION = 0.5
ESCAPED_FRACTION = 0.9  #: nearly_escaped, and with no contact left escape_complete
#: the blastocyst is wholly out (run.stop_when_escaped) with no contact left and this share of it outside the zona's
#: sphere (not 1: the trailing pole's last stress points sit on the sphere; refine 2 of case 1: 0.99997)
WHOLLY_ESCAPED_FRACTION = 0.999


def _event(name: str, row: dict) -> dict:
    keys = ("step", "time", "hours", "pressure", "pressure_kPa", "volume_ratio", "cavity_volume_pL",
            "blastocyst_diameter_um")
    return {"name": name, **{k: row[k] for k in keys if k in row}}


def _finite(row: dict, key: str) -> bool:
    value = row.get(key)
    return value is not None and not (isinstance(value, float) and math.isnan(value))


def detect(history: list[dict]) -> list[dict]:
    """The events of the module docstring found in ``history`` (rows in time order): [{name, time, hours, ...}]."""
    events, found = [], set()

    def mark(name: str, row: dict) -> None:
        if name not in found:
            found.add(name)
            events.append(_event(name, row))

    best_contact, slope0, top = 0.0, None, 0.0
    stable = bool(history) and _finite(history[0], "lowest_eigenvalue") and history[0]["lowest_eigenvalue"] > 0
    for prev, row in zip(history, history[1:]):
        if _finite(row, "lowest_eigenvalue"):
            if row["lowest_eigenvalue"] > 0:
                stable = True
            elif stable and "bifurcation" not in found:
                mark("bifurcation", row)
                events[-1].update(membrane_stress=row.get("membrane_stress", math.nan),
                                  lowest_eigenvalue=row["lowest_eigenvalue"])
                shape = row.get("stability_mode_at")
                if shape is not None:  # rows of this session (not those read back on resume)
                    events[-1].update(mode_body=shape.body, mode_polar_angle_deg=shape.polar_angle,
                                      mode_radius=shape.radius, mode_spread=shape.spread)
        if _finite(row, "escaped_fraction") and row["escaped_fraction"] > BULGING_FRACTION:
            mark("bulging_onset", row)
            if row["escaped_fraction"] >= HALF_ESCAPED_FRACTION:
                mark("half_escaped", row)
            if row["escaped_fraction"] >= ESCAPED_FRACTION:
                mark("nearly_escaped", row)
        if _finite(row, "zona_contact_fraction"):
            best_contact = max(best_contact, prev["zona_contact_fraction"])
            if best_contact > 0 and row["zona_contact_fraction"] < SEPARATION_DROP * best_contact:
                mark("separation_onset", row)
        if _finite(row, "contact_fraction"):
            if row["contact_fraction"] == 0 and row.get("escaped_fraction", 0) >= ESCAPED_FRACTION:
                mark("escape_complete", row)
        top = max(top, prev["pressure"], row["pressure"])
        dV = row["volume_ratio"] - prev["volume_ratio"]
        if dV > 0:
            slope = (row["pressure"] - prev["pressure"]) / dV
            if slope0 is None and slope > 0:  # a driven volume may start with an inertial dip of the pressure
                slope0 = slope
            if slope0 is not None and slope < LIMIT_SLOPE * slope0 and row["pressure"] >= LIMIT_NEAR_TOP * top:
                mark("limit_point", row)
        if row.get("stiffened_fraction", 0) > 0:
            mark("stiffening_onset", row)
    if history:
        events.append(_event("termination", history[-1]))
    return sorted(events, key=lambda e: e["step"])
