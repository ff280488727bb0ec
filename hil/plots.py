"""PNG plots of a run directory: pose, legs, tracking error, lateness, PWM."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.errors import InputError
from hil.telemetry import LEGS, POSE

Array = npt.NDArray[np.float64]


def read_telemetry(path: Path) -> dict[str, Array]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a telemetry CSV ({type(exc).__name__})") from None
    if len(rows) < 2:
        raise InputError(f"{path}: no telemetry rows")
    head = rows[0]
    cols: dict[str, Array] = {}
    for j, name in enumerate(head):
        vals = []
        for r in rows[1:]:
            cell = r[j] if j < len(r) else ""
            try:
                vals.append(float(cell) if cell != "" else np.nan)
            except ValueError:
                vals.append(np.nan)
        cols[name] = np.asarray(vals)
    k = head.index("phase") if "phase" in head else None
    cols["_phase"] = np.asarray([r[k] if k < len(r) else "" for r in rows[1:]]) if k is not None \
        else np.asarray([])
    return cols


def _read_summary(path: Path) -> dict[str, Any]:
    """The run's summary.json for the titles; none is fine, a broken one is said."""
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    except (UnicodeDecodeError, ValueError):
        raise InputError(f"{path}: not JSON (a run's summary.json)") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: not a run's summary (a JSON object)")
    return data


_POSE_COLS = (*(f"cmd_{p}" for p in POSE), *(f"meas_{p}" for p in POSE))


def _finish(fig: Any, ax: Any, title: str, ylabel: str | None = None, ncol: int = 1) -> Any:
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    ax.set_xlabel("t (s)")
    ax.set_title(title)
    ax.legend(fontsize=8, ncol=ncol)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _pose(plt: Any, t: Array, d: dict[str, Array], summary: dict[str, Any], title: str) -> Any:
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, p in enumerate(POSE[:3]):
        axes[0].plot(t, d[f"cmd_{p}"] * 1000, label=f"cmd {p[0]}", color=f"C{k}")
        axes[0].plot(t, d[f"meas_{p}"] * 1000, "--", color=f"C{k}", lw=1)
    for k, p in enumerate(POSE[3:]):
        axes[1].plot(t, np.degrees(d[f"cmd_{p}"]), label=f"cmd {p.split('_')[0]}", color=f"C{k}")
        axes[1].plot(t, np.degrees(d[f"meas_{p}"]), "--", color=f"C{k}", lw=1)
    axes[0].set_ylabel("translation (mm)")
    axes[0].set_title(f"{title}: pose, commanded (solid) and measured by FK (dashed)")
    axes[0].legend(fontsize=8, ncol=3)
    axes[0].grid(alpha=0.3)
    return _finish(fig, axes[1], "", "rotation (°)", ncol=3)


def _legs(plt: Any, t: Array, d: dict[str, Array], summary: dict[str, Any], title: str) -> Any:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for i in LEGS:
        ax.plot(t, d[f"cmd_leg{i}_m"] * 1000, color=f"C{i - 1}", label=f"leg {i}")
        ax.plot(t, d[f"meas_leg{i}_m"] * 1000, "--", color=f"C{i - 1}", lw=1)
    return _finish(fig, ax, f"{title}: legs, commanded (solid) and measured (dashed)",
                   "leg length (mm)", ncol=6)


def _error(plt: Any, t: Array, d: dict[str, Array], summary: dict[str, Any], title: str) -> Any:
    lag = float(summary.get("tracking_latency_s", 0.0))
    fig, ax = plt.subplots(figsize=(9, 4))
    ref = {p: np.interp(t - lag, t, d[f"cmd_{p}"]) for p in POSE}
    err = np.sqrt(sum((d[f"meas_{p}"] - ref[p]) ** 2 for p in POSE[:3]))
    ang = np.max([np.abs(np.degrees(d[f"meas_{p}"] - ref[p])) for p in POSE[3:]], axis=0)
    ax.plot(t, err * 1000, label="position error (mm)")
    ax.plot(t, ang, label="largest angle error (°)")
    return _finish(fig, ax, f"{title}: tracking error against the command {lag * 1000:.0f} ms earlier")


def _lateness(plt: Any, t: Array, d: dict[str, Array], summary: dict[str, Any], title: str) -> Any:
    fig, ax = plt.subplots(figsize=(6, 4))
    late = d["late_ms"]
    ax.hist(late[np.isfinite(late)], bins=50)
    ax.set_xlabel("lateness (ms)")
    ax.set_ylabel("ticks")
    ax.set_yscale("log")
    ax.set_title(f"{title}: tick lateness ({summary.get('clock', '?')} clock)")
    fig.tight_layout()
    return fig


def _pwm(plt: Any, t: Array, d: dict[str, Array], summary: dict[str, Any], title: str) -> Any:
    fig, ax = plt.subplots(figsize=(9, 4))
    for i in LEGS:
        ax.plot(t, d[f"pwm{i}_us"], label=f"leg {i}")
    return _finish(fig, ax, f"{title}: servo pulse widths (50 Hz frames)", "PWM pulse width (µs)",
                   ncol=6)


# name -> (the columns it draws from, how)
_FIGURES: dict[str, tuple[tuple[str, ...], Callable[..., Any]]] = {
    "pose.png": (_POSE_COLS, _pose),
    "legs.png": ((*(f"cmd_leg{i}_m" for i in LEGS), *(f"meas_leg{i}_m" for i in LEGS)), _legs),
    "error.png": (_POSE_COLS, _error),
    "lateness.png": (("late_ms",), _lateness),
    "pwm.png": (tuple(f"pwm{i}_us" for i in LEGS), _pwm),
}


def plot_run(run_dir: Path, skipped: list[str] | None = None) -> list[Path]:
    """Every figure the telemetry has the columns for (a ``--telemetry slim`` run has
    only the lateness); the others are named in ``skipped`` with what they lacked."""
    import matplotlib  # lazy: matplotlib, only when plots are asked for

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: matplotlib

    path = run_dir / "telemetry.csv"
    data = read_telemetry(path)
    if "t_s" not in data:
        raise InputError(f"{path}: no t_s column: not a stewart-hil telemetry file")
    drawable = []
    for name, (cols, draw) in _FIGURES.items():
        missing = [c for c in cols if c not in data]
        if not missing:
            drawable.append((name, draw))
        elif skipped is not None:
            skipped.append(f"{name}: the telemetry has no {missing[0]}"
                           + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    if not drawable:
        raise InputError(f"{path}: none of the figures' columns are there "
                         f"(pose, legs, late_ms, pwm): not a stewart-hil telemetry file")
    summary = _read_summary(run_dir / "summary.json")
    title = f"{summary.get('trajectory', run_dir.name)} on {summary.get('backend', '?')}"
    written: list[Path] = []
    for name, draw in drawable:
        fig = draw(plt, data["t_s"], data, summary, title)
        fig.savefig(run_dir / name, dpi=100)
        plt.close(fig)
        written.append(run_dir / name)
    return written
