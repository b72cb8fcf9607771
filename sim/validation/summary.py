"""Summaries of a batch (:func:`summarise_batch`): RMSE against the bound, coverage of the
95 % intervals, odometry improvement."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from calib.types import (
    Array,
    ModelName,
)
from sim.validation.robots import model_key, parameter_names
from sim.validation.scenario import ODOMETRY_ROBOTS, Z95, Scenario


# ---------------------------------------------------------------------------- summaries
def report_scale(param: str) -> tuple[float, str]:
    """Factor and unit of a parameter in reports: skews in deg, lengths in mm."""
    return (float(np.degrees(1.0)), "deg") if param.startswith("skew") else (1e3, "mm")


def column(rows: Sequence[Mapping[str, Any]], key: str) -> Array:
    return np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows])


def summarise_model(rows: Sequence[Mapping[str, Any]], scenario: Scenario,
                    model: ModelName) -> dict[str, Any]:
    """Figures of one model over the rows of one sweep point.

    Returns
    -------
    dict
        ``robots``, ``ok``, ``unreliable``, ``failed`` (counts), ``reasons`` (the first few
        failure reasons) and ``parameters``: per parameter ``unit``, ``rmse`` and ``crb`` (the
        root-mean-square Cramer-Rao std) in report units, ``rmse_over_crb``,
        ``mean_reported_std`` and ``coverage_95`` (fraction of robots whose true value is inside
        the reported 95 % interval), over the robots with a reliable estimate.
    """
    key = model_key(model)
    status = [r.get(f"{key}_status") for r in rows]
    ok = [r for r, s in zip(rows, status, strict=True) if s == "ok"]
    params = {}
    for p in parameter_names(scenario, model):
        scale, unit = report_scale(p)
        err = column(ok, f"{key}_err_{p}") * scale
        std = column(ok, f"{key}_std_{p}") * scale
        crb = column(ok, f"{key}_crb_{p}") * scale
        rmse = float(np.sqrt(np.mean(err**2))) if ok else math.nan
        crb_rms = float(np.sqrt(np.mean(crb**2))) if ok else math.nan
        params[p] = {"unit": unit, "rmse": rmse, "crb": crb_rms,
                     "rmse_over_crb": rmse / crb_rms if ok else math.nan,
                     "mean_reported_std": float(np.mean(std)) if ok else math.nan,
                     "coverage_95": float(np.mean(np.abs(err) <= Z95 * std)) if ok
                     else math.nan}
    reasons = [r.get(f"{key}_reason") for r, s in zip(rows, status, strict=True) if s != "ok"]
    return {"robots": len(rows), "ok": len(ok), "unreliable": status.count("unreliable"),
            "failed": status.count("failed"), "reasons": sorted({str(x) for x in reasons})[:5],
            "parameters": params}


def summarise_odometry(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Median held-out final position errors (m) of dead reckoning and the EKF per robot, and
    the improvement of each calibrated robot over the nominal one (median ratio)."""
    out: dict[str, Any] = {}
    for kind in ("dr_final", "ekf_final", "dr_ape"):
        med = {}
        for robot in ODOMETRY_ROBOTS:
            col = column(rows, f"{kind}_{robot}_m")
            med[robot] = float(np.nanmedian(col)) if np.isfinite(col).any() else math.nan
        out[f"{kind}_median_m"] = med
        nominal = column(rows, f"{kind}_nominal_m")
        gains = {}
        for robot in ("shared", "per_wheel", "true"):
            ratio = nominal / column(rows, f"{kind}_{robot}_m")
            gains[robot] = float(np.nanmedian(ratio)) if np.isfinite(ratio).any() else math.nan
        out[f"{kind}_improvement"] = gains
    return out


def summarise_batch(rows: Sequence[Mapping[str, Any]], scenario: Scenario) -> dict[str, Any]:
    """The ``summary.json`` of a batch: per sweep point, per model and the odometry."""
    points = []
    for k, (value, point) in enumerate(scenario.points):
        sub = [r for r in rows if r["point"] == k]
        seconds = column(sub, "seconds_total")
        points.append({
            "point": k, "sweep_value": value, "robots": len(sub),
            "models": {m: summarise_model(sub, point, m) for m in point.models},
            "odometry": summarise_odometry(sub),
            "seconds_per_robot": float(np.mean(seconds)) if sub else math.nan,
        })
    return {"scenario": scenario.name, "sweep_parameter": scenario.sweep_parameter,
            "robots": len(rows), "points": points}
