"""Tables, figure and summary of the power study (:mod:`sim.power`) for ``omnical power``.

- :func:`summarise`: the verdict and supporting figures as a plain mapping (the ``--json``
  document), :func:`format_summary` the same as text;
- :func:`write_csv` (``power_grid.csv``, :data:`CSV_COLUMNS`): one row per grid point with the
  worst wheel's figures, the ratio to each limit and whether the point is admissible;
- :func:`write_png` (``power.png``): worst-wheel mechanical power and load ratio over speed x
  acceleration (in the worst direction), the load ratio over direction x speed when cruising,
  and each limit's ratio over direction at the design point; inadmissible regions hatched, the
  design targets marked.

Files are written whole or not at all. The study itself is computed by :mod:`sim.power`; this
module only presents it, as :mod:`calib.report` does for a calibration.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from calib.files import atomic_write
from calib.report import pyplot, save_png
from calib.robot import Robot
from calib.types import Array, PathLike
from sim.dynamic import DynamicParams
from sim.power import (
    HARD_LIMITS,
    LIMIT_NAMES,
    VALUE_KEYS,
    DesignVerdict,
    PowerStudy,
    design_verdict,
    max_admissible_accel,
    max_admissible_speed,
)

PNG_NAME = "power.png"
CSV_NAME = "power_grid.csv"


def write_files(folder: PathLike, study: PowerStudy, verdict: DesignVerdict,
                robot_name: str) -> dict[str, str]:
    """Write :data:`CSV_NAME` and :data:`PNG_NAME` into ``folder`` (created if missing).

    Returns
    -------
    dict
        ``{"png": path, "csv": path}`` as strings (the ``files`` entry of the summary).
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(study, out / CSV_NAME)
    write_png(study, verdict, out / PNG_NAME, robot_name)
    return {"png": str(out / PNG_NAME), "csv": str(out / CSV_NAME)}


def summarise(robot: Robot, params: DynamicParams, study: PowerStudy,
              verdict: DesignVerdict) -> dict[str, Any]:
    """The verdict and supporting figures as a plain mapping (the ``--json`` document)."""
    v, a = verdict.speed_mps, verdict.accel_mps2
    probe = np.arange(0.0, 60.0 + 1e-9, 5.0)  # one symmetry sector of the three-wheel robot
    probe = np.arange(0.0, 360.0, 5.0) if _skewed(robot) else probe
    cruise = design_verdict(robot, params, v, 0.0)
    launch = design_verdict(robot, params, 0.0, a)
    vmax = max_admissible_speed(robot, params, 0.0, probe)
    amax = max_admissible_accel(robot, params, 0.0, probe)
    vmax_hard_at_a = max_admissible_speed(robot, params, a, probe, hard_only=True)
    return {
        "robot": robot.name,
        "motor": params.motor.name,
        "gear": params.gear.name,
        "design_point": verdict.to_dict(),
        "speed_only": cruise.to_dict(),
        "acceleration_only": launch.to_dict(),
        "max_cruise_speed_mps": {"worst_direction": float(vmax.min()),
                                 "best_direction": float(vmax.max()),
                                 "best_direction_deg": float(probe[int(np.argmax(vmax))])},
        "max_accel_from_rest_mps2": {"worst_direction": float(amax.min()),
                                     "best_direction": float(amax.max())},
        "max_speed_at_target_accel_hard_limits_mps": {
            "worst_direction": float(vmax_hard_at_a.min()),
            "best_direction": float(vmax_hard_at_a.max())},
        "grid": {"speeds_mps": [float(study.speeds_mps[0]), float(study.speeds_mps[-1]),
                                len(study.speeds_mps)],
                 "accels_mps2": [float(study.accels_mps2[0]), float(study.accels_mps2[-1]),
                                 len(study.accels_mps2)],
                 "directions_deg": len(study.directions_deg),
                 "admissible_fraction": float(study.admissible.mean())},
        "limits": dict(zip(LIMIT_NAMES, study.limits.as_array().tolist(), strict=True)),
    }


def _skewed(robot: Robot) -> bool:
    beta = np.degrees(robot.beta) % 360.0
    sym = robot.n_wheels == 3 and np.allclose(np.sort(beta), [0.0, 120.0, 240.0])
    same = np.allclose(robot.radius, robot.radius[0]) and np.allclose(robot.arm, robot.arm[0])
    return not (sym and same and np.allclose(robot.skew, 0.0))


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable verdict."""
    dp = s["design_point"]
    lines = [f"power study of {s['robot']} ({s['motor']}, {s['gear']})"]

    def verdict_line(label: str, d: dict[str, Any]) -> str:
        if d["feasible_in_all_directions"]:
            where = "feasible in every direction"
        elif d["feasible_in_some_direction"]:
            ranges = ", ".join(f"{lo:g}-{hi:g}" for lo, hi in d["admissible_direction_ranges_deg"])
            where = f"feasible only in directions {ranges} deg"
        else:
            hard = d["hard_admissible_direction_ranges_deg"]
            extra = ("; speed and voltage limits hold in "
                     + ", ".join(f"{lo:g}-{hi:g}" for lo, hi in hard) + " deg") if hard else ""
            where = f"NOT feasible in any direction{extra}"
        return f"{label}: {where}"

    lines.append(verdict_line(
        f"design point {dp['speed_mps']:.2f} m/s ({dp['speed_mps'] * 3.6:.1f} km/h) and "
        f"{dp['accel_mps2']:.2f} m/s^2", dp))
    lines.append("  worst case over directions and wheels (margin = 1 - demand/limit):")
    limits = s["limits"]
    for name, key, unit, scale in zip(LIMIT_NAMES, VALUE_KEYS, ("mNm", "rpm", "Nm", "W", "V"),
                                      (1e3, 1.0, 1.0, 1.0, 1.0), strict=True):
        w = dp["worst_case"][name]
        lines.append(f"    {name:<19s} {w[key]:9.1f} {unit:<4s} (limit {limits[name] * scale:g}, "
                     f"margin {w['margin'] * 100:+6.1f} %, at {w['direction_deg']:g} deg)")
    e = dp["worst_case"]["electrical power"]
    lines.append(f"    electrical power    {e['electrical_power_w']:9.1f} W    "
                 f"(current {e['current_a']:.2f} A)")
    lines.append(verdict_line(f"speed alone {dp['speed_mps']:.2f} m/s", s["speed_only"]))
    lines.append(verdict_line(f"acceleration alone {dp['accel_mps2']:.2f} m/s^2",
                              s["acceleration_only"]))
    vm, am = s["max_cruise_speed_mps"], s["max_accel_from_rest_mps2"]
    hv = s["max_speed_at_target_accel_hard_limits_mps"]
    lines.append(f"max cruise speed {vm['worst_direction']:.2f}-{vm['best_direction']:.2f} m/s "
                 f"({vm['worst_direction'] * 3.6:.1f}-{vm['best_direction'] * 3.6:.1f} km/h, best "
                 f"at {vm['best_direction_deg']:g} deg); max continuous acceleration from rest "
                 f"{am['worst_direction']:.2f}-{am['best_direction']:.2f} m/s^2; at "
                 f"{dp['accel_mps2']:g} m/s^2 the speed/voltage limits allow "
                 f"{hv['worst_direction']:.2f}-{hv['best_direction']:.2f} m/s")
    lines.append(f"wrote {s['files']['png']} and {s['files']['csv']}")
    return "\n".join(lines) + "\n"


CSV_COLUMNS = ("speed_mps", "accel_mps2", "direction_deg", "worst_wheel", "motor_speed_rpm",
               "motor_torque_mnm", "motor_current_a", "motor_voltage_v", "electrical_power_w",
               "mechanical_power_w", "gear_output_torque_nm",
               *[f"ratio_{n.replace(' ', '_')}" for n in LIMIT_NAMES],
               "worst_ratio", "binding_limit", "admissible")


def grid_table(study: PowerStudy) -> Array:
    """The CSV rows as a float array, shape (S*A*D, len(CSV_COLUMNS)).

    Per grid point the figures of the worst wheel (largest ratio), the worst-wheel ratio per
    limit, the binding limit's index in :data:`sim.power.LIMIT_NAMES` and 1/0 admissible.
    """
    d = study.demand
    s, a, k = np.meshgrid(study.speeds_mps, study.accels_mps2, study.directions_deg,
                          indexing="ij")
    wheel = study.ratios.max(axis=-1).argmax(axis=-1)  # (S, A, D)

    def pick(x: Array) -> Array:
        return np.take_along_axis(x, wheel[..., None], axis=-1)[..., 0]

    cols = [s, a, k, wheel.astype(float), pick(d.motor_speed_rpm),
            pick(d.motor_shaft_torque_nm) * 1e3, pick(d.motor_current_a), pick(d.motor_voltage_v),
            pick(d.electrical_power_w), pick(d.mechanical_power_w), pick(d.wheel_torque_nm)]
    cols += [study.limit_ratio[..., j] for j in range(len(LIMIT_NAMES))]
    cols += [study.worst_ratio, study.binding_limit.astype(float), study.admissible.astype(float)]
    return np.stack([c.ravel() for c in cols], axis=-1)


def write_csv(study: PowerStudy, path: PathLike) -> None:
    """Write :func:`grid_table` with a header line, atomically."""
    with atomic_write(path) as fh:
        np.savetxt(fh, grid_table(study), delimiter=",", fmt="%.5g",
                   header=",".join(CSV_COLUMNS), comments="")


def write_png(study: PowerStudy, verdict: DesignVerdict, path: PathLike, robot_name: str) -> None:
    """Four-panel figure (module docstring), atomically."""
    plt = pyplot()
    # Not at the top: matplotlib would slow every omnical start (calib.report.pyplot).
    from matplotlib.colors import BoundaryNorm

    v, a = study.speeds_mps, study.accels_mps2
    tv, ta = verdict.speed_mps, verdict.accel_mps2
    worst_dir = study.worst_ratio.max(axis=-1)  # (S, A)
    power = np.abs(study.demand.mechanical_power_w).max(axis=(-1, -2))  # (S, A)
    levels = [0, 0.25, 0.5, 0.75, 1.0, 1.5, 2, 3, 4, 6]
    cmap = plt.get_cmap("RdYlGn_r", len(levels))
    norm = BoundaryNorm(levels, cmap.N, extend="max")

    fig, axes = plt.subplots(2, 2, figsize=(13, 10), constrained_layout=True)
    fig.suptitle(f"Power study of {robot_name}: worst wheel, pure translation "
                 f"(hatched: a limit is exceeded)", fontsize=13)

    def target(ax: Any, x: float, y: float) -> None:
        ax.axvline(x, color="k", ls="--", lw=1)
        ax.axhline(y, color="k", ls="--", lw=1)
        ax.plot([x], [y], marker="*", ms=16, color="white", mec="k", zorder=5)

    def hatch(ax: Any, x: Array, y: Array, ratio: Array) -> None:
        ax.contourf(x, y, ratio, levels=[1.0, np.inf], colors="none", hatches=["///"])
        ax.contour(x, y, ratio, levels=[1.0], colors="k", linewidths=1.6)

    ax = axes[0, 0]
    m = ax.pcolormesh(v, a, power.T, shading="gouraud", cmap="viridis")
    fig.colorbar(m, ax=ax, label="mechanical power per motor [W]")
    cs = ax.contour(v, a, power.T, levels=[study.limits.motor_power_w], colors="w",
                    linewidths=1.2, linestyles=":")
    ax.clabel(cs, fmt=lambda x: f"{x:g} W")
    hatch(ax, v, a, worst_dir.T)
    target(ax, tv, ta)
    ax.set(title="power of the most loaded motor, worst direction", xlabel="speed [m/s]",
           ylabel="acceleration [m/s$^2$]")

    ax = axes[0, 1]
    m = ax.pcolormesh(v, a, worst_dir.T, shading="nearest", cmap=cmap, norm=norm)
    hatch(ax, v, a, worst_dir.T)
    target(ax, tv, ta)
    ax.set(title="load ratio, worst direction (max demand/limit over wheels and limits)",
           xlabel="speed [m/s]", ylabel="acceleration [m/s$^2$]")
    fig.colorbar(m, ax=ax, label="load ratio (>1 inadmissible)")

    ax = axes[1, 0]
    j0 = int(np.argmin(a))
    ratio_vd = study.worst_ratio[:, j0, :]  # (S, D)
    dirs = study.directions_deg
    m = ax.pcolormesh(dirs, v, ratio_vd, shading="nearest", cmap=cmap, norm=norm)
    hatch(ax, dirs, v, ratio_vd)
    ax.axhline(tv, color="k", ls="--", lw=1)
    ax.set(title=f"load ratio over direction and speed, cruising ({a[j0]:g} m/s$^2$)",
           xlabel="direction of travel in the body frame [deg]", ylabel="speed [m/s]")
    ax.set_xticks(np.arange(0, 361, 60))
    fig.colorbar(m, ax=ax, label="load ratio (>1 inadmissible)")

    ax = axes[1, 1]
    names = LIMIT_NAMES
    for j, name in enumerate(names):
        style = "-" if j in HARD_LIMITS else "--"
        ax.plot(verdict.directions_deg, verdict.limit_ratio[:, j], style, lw=1.8, label=name)
    ax.axhline(1.0, color="k", lw=1.2)
    worst = verdict.limit_ratio.max(axis=-1)
    ax.fill_between(verdict.directions_deg, 1.0, np.maximum(worst, 1.0), color="none",
                    hatch="///", edgecolor="0.5", lw=0)
    ax.set(title=f"design point {tv:.2f} m/s ({tv * 3.6:.0f} km/h), {ta:g} m/s$^2$: "
                 "ratio per limit", xlabel="direction of travel in the body frame [deg]",
           ylabel="worst wheel demand / limit", xlim=(0, 360))
    ax.set_xticks(np.arange(0, 361, 60))
    ax.set_ylim(0.0, 1.4 * float(np.max(verdict.limit_ratio)))
    ax.legend(loc="upper center", ncol=3, fontsize=9,
              title="solid: hard limit, dashed: continuous rating", title_fontsize=9)
    ax.grid(alpha=0.3)

    save_png(fig, path, dpi=110)
