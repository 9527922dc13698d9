"""PNG figures of a benchmark run (matplotlib ``Figure`` on the Agg canvas, no pyplot state).

* reconstruction vs truth per method: Fig. 8 (dC_af) and Fig. 9-11 (f_gamma, dR_s), one seed at
  10 ms; the axis is scaled to the truth (the pointwise eq. 24 leaves it by orders of magnitude);
* detection delay vs false-alarm rate as the detection threshold is swept
  (:mod:`benchmarks.sweep`), one panel per period, the operating threshold marked; thresholds so
  low that the alarm never ends are not drawn.
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sbwsim.plots import FAULT_AXES

COLOURS = MappingProxyType({"ecu-smo": "tab:blue", "paper-eq22": "tab:red", "kalman-chi2": "tab:orange",
                            "augmented-kf": "tab:green"})
_DPI = 110


def _save(figure: Figure, path: Path) -> Path:
    FigureCanvasAgg(figure)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=_DPI)
    return path


def reconstruction_figure(series: dict[str, dict], faults: tuple[str, ...], title: str, path: Path) -> Path:
    """Truth and each method's reconstruction of ``faults`` (one axis per fault)."""
    figure = Figure(figsize=(9.0, 2.8 * len(faults) + 0.6))
    axes = figure.subplots(len(faults), 1, sharex=True, squeeze=False)[:, 0]
    any_series = next(iter(series.values()))
    time_s = np.asarray(any_series["time_s"])
    for axis, fault in zip(axes, faults):
        truth = np.asarray(any_series["truth"][fault])
        for method, data in series.items():
            noisy = method == "paper-eq22"
            axis.plot(time_s, data["reconstructed"][fault], color=COLOURS.get(method), lw=0.5 if noisy else 1.2,
                      alpha=0.35 if noisy else 0.95, zorder=1 if noisy else 3,
                      label=f"{method} (clipped)" if noisy else method)
        axis.plot(time_s, truth, color="black", lw=1.4, ls="--", label="truth", zorder=4)
        span = max(float(np.max(np.abs(truth))), 1e-12)
        axis.set_ylim(float(truth.min()) - 0.6 * span, float(truth.max()) + 0.6 * span)
        label, unit = FAULT_AXES[fault]
        axis.set_ylabel(f"{label} [{unit}]")
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]")
    figure.suptitle(title)
    figure.tight_layout()
    return _save(figure, path)


def sweep_figure(curves: list[dict], path: Path) -> Path:
    """Delay median vs false alarms per minute, one line per method, one panel per period."""
    periods = sorted({c["period_s"] for c in curves}, reverse=True)
    figure = Figure(figsize=(5.2 * len(periods), 4.2))
    axes = figure.subplots(1, len(periods), squeeze=False)[0]
    for axis, period in zip(axes, periods):
        for curve in (c for c in curves if c["period_s"] == period):
            points = _unsaturated([p for p in curve["points"] if p["false_alarms_per_min"] is not None])
            fa = np.array([p["false_alarms_per_min"] for p in points])
            delay = np.array([np.nan if p["delay_median_s"] is None else p["delay_median_s"] for p in points])
            colour = COLOURS.get(curve["method"])
            axis.plot(fa, delay, marker="o", ms=3, lw=1.0, color=colour, label=curve["method"])
            operating = [i for i, p in enumerate(points) if abs(p["multiplier"] - 1.0) < 1e-9]
            if operating:
                i = operating[0]
                axis.plot(fa[i], delay[i], marker="*", ms=14, color=colour, mec="black")
        axis.axvline(0.1, color="gray", lw=0.8, ls=":")
        axis.set_xscale("symlog", linthresh=0.1)
        axis.set_xlim(left=-0.03)
        axis.set_xlabel("false alarms per minute (no-fault-60s)")
        axis.set_ylabel("detection delay median [s] (paper-fig8)")
        axis.set_title(f"{period * 1000:g} ms; star: operating threshold; dotted: 0.1 / min", fontsize=10)
        axis.grid(alpha=0.3, which="both")
        axis.legend(fontsize=8)
    figure.tight_layout()
    return _save(figure, path)


def _unsaturated(points: list[dict]) -> list[dict]:
    """Drop the thresholds below the one with the most alarms: there the alarm merges into one
    long episode per run and its count falls again (kept in the JSON, not drawn)."""
    if not points:
        return points
    ordered = sorted(points, key=lambda p: p["multiplier"])
    peak = max(range(len(ordered)), key=lambda i: (ordered[i]["false_alarms_per_min"], -i))
    return ordered[peak:]


def draw_all(records: list[dict], curves: list[dict], directory: Path) -> dict[str, str]:
    """Every figure of a run into ``directory``; returns ``{figure: path}``."""
    by_scenario: dict[str, dict[str, dict]] = {}
    for record in records:
        if "series" in record:
            by_scenario.setdefault(record["scenario"], {})[record["method"]] = record["series"]
    paths = {}
    if "paper-fig8" in by_scenario:
        paths["fig8"] = reconstruction_figure(by_scenario["paper-fig8"], ("cornering_stiffness",),
                                              "paper-fig8 (seed 1, 10 ms): ΔC_af", directory / "benchmarks-fig8.png")
    if "paper-fig9-11" in by_scenario:
        paths["fig9-11"] = reconstruction_figure(by_scenario["paper-fig9-11"], ("yaw_rate_sensor", "damping"),
                                                 "paper-fig9-11 (seed 1, 10 ms): f_γ and ΔR_s",
                                                 directory / "benchmarks-fig9-11.png")
    if curves:
        paths["sweep"] = sweep_figure(curves, directory / "benchmarks-sweep.png")
    return {name: str(path) for name, path in paths.items()}
