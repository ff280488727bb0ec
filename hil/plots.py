"""PNG plots of a run directory: pose, legs, tracking error, lateness, PWM."""

from __future__ import annotations

import csv
import json
from pathlib import Path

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
    cols["_phase"] = np.asarray([r[head.index("phase")] for r in rows[1:]]) if "phase" in head \
        else np.asarray([])
    return cols


def _needs() -> dict[str, tuple[str, ...]]:
    """The columns each figure draws from (error.png: the pose's, like pose.png)."""
    return {
        "pose.png": (*(f"cmd_{p}" for p in POSE), *(f"meas_{p}" for p in POSE)),
        "legs.png": (*(f"cmd_leg{i}_m" for i in LEGS), *(f"meas_leg{i}_m" for i in LEGS)),
        "error.png": (*(f"cmd_{p}" for p in POSE), *(f"meas_{p}" for p in POSE)),
        "lateness.png": ("late_ms",),
        "pwm.png": tuple(f"pwm{i}_us" for i in LEGS),
    }


def plot_run(run_dir: Path, skipped: list[str] | None = None) -> list[Path]:
    """Every figure the telemetry has the columns for (a ``--telemetry slim`` run has
    only the lateness); the others are named in ``skipped`` with what they lacked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = run_dir / "telemetry.csv"
    data = read_telemetry(path)
    if "t_s" not in data:
        raise InputError(f"{path}: no t_s column: not a stewart-hil telemetry file")
    drawable: set[str] = set()
    for name, cols in _needs().items():
        missing = [c for c in cols if c not in data]
        if missing:
            if skipped is not None:
                skipped.append(f"{name}: the telemetry has no {missing[0]}"
                               + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
        else:
            drawable.add(name)
    if not drawable:
        raise InputError(f"{path}: none of the figures' columns are there "
                         f"(pose, legs, late_ms, pwm): not a stewart-hil telemetry file")
    summary_path = run_dir / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    title = f"{summary.get('trajectory', run_dir.name)} on {summary.get('backend', '?')}"
    t = data["t_s"]
    written: list[Path] = []

    def save(fig: object, name: str) -> None:
        path = run_dir / name
        fig.savefig(path, dpi=100)  # type: ignore[attr-defined]
        plt.close(fig)  # type: ignore[arg-type]
        written.append(path)

    if "pose.png" in drawable:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for k, p in enumerate(POSE[:3]):
            axes[0].plot(t, data[f"cmd_{p}"] * 1000, label=f"cmd {p[0]}", color=f"C{k}")
            axes[0].plot(t, data[f"meas_{p}"] * 1000, "--", color=f"C{k}", lw=1)
        axes[0].set_ylabel("translation (mm)")
        for k, p in enumerate(POSE[3:]):
            axes[1].plot(t, np.degrees(data[f"cmd_{p}"]), label=f"cmd {p.split('_')[0]}", color=f"C{k}")
            axes[1].plot(t, np.degrees(data[f"meas_{p}"]), "--", color=f"C{k}", lw=1)
        axes[1].set_ylabel("rotation (°)")
        axes[1].set_xlabel("t (s)")
        for ax in axes:
            ax.legend(fontsize=8, ncol=3)
            ax.grid(alpha=0.3)
        axes[0].set_title(f"{title}: pose, commanded (solid) and measured by FK (dashed)")
        fig.tight_layout()
        save(fig, "pose.png")

    if "legs.png" in drawable:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for i in LEGS:
            ax.plot(t, data[f"cmd_leg{i}_m"] * 1000, color=f"C{i - 1}", label=f"leg {i}")
            ax.plot(t, data[f"meas_leg{i}_m"] * 1000, "--", color=f"C{i - 1}", lw=1)
        ax.set_ylabel("leg length (mm)")
        ax.set_xlabel("t (s)")
        ax.set_title(f"{title}: legs, commanded (solid) and measured (dashed)")
        ax.legend(fontsize=8, ncol=6)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "legs.png")

    if "error.png" in drawable:
        lag = float(summary.get("tracking_latency_s", 0.0))
        fig, ax = plt.subplots(figsize=(9, 4))
        err = np.zeros_like(t)
        for p in POSE[:3]:
            ref = np.interp(t - lag, t, data[f"cmd_{p}"])
            err += (data[f"meas_{p}"] - ref) ** 2
        ax.plot(t, np.sqrt(err) * 1000, label="position error (mm)")
        ang = np.zeros_like(t)
        for p in POSE[3:]:
            ref = np.interp(t - lag, t, data[f"cmd_{p}"])
            ang = np.maximum(ang, np.abs(np.degrees(data[f"meas_{p}"] - ref)))
        ax.plot(t, ang, label="largest angle error (°)")
        ax.set_xlabel("t (s)")
        ax.set_title(f"{title}: tracking error against the command {lag * 1000:.0f} ms earlier")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "error.png")

    if "lateness.png" in drawable:
        fig, ax = plt.subplots(figsize=(6, 4))
        late = data["late_ms"]
        ax.hist(late[np.isfinite(late)], bins=50)
        ax.set_xlabel("lateness (ms)")
        ax.set_ylabel("ticks")
        ax.set_yscale("log")
        ax.set_title(f"{title}: tick lateness ({summary.get('clock', '?')} clock)")
        fig.tight_layout()
        save(fig, "lateness.png")

    if "pwm.png" in drawable:
        fig, ax = plt.subplots(figsize=(9, 4))
        for i in LEGS:
            ax.plot(t, data[f"pwm{i}_us"], label=f"leg {i}")
        ax.set_ylabel("PWM pulse width (µs)")
        ax.set_xlabel("t (s)")
        ax.set_title(f"{title}: servo pulse widths (50 Hz frames)")
        ax.legend(fontsize=8, ncol=6)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        save(fig, "pwm.png")
    return written
