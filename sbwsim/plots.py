"""PNG figures of one run, in the spirit of the paper's Fig. 6 (states) and Fig. 8/10/11 (faults).

Figures are drawn on :class:`matplotlib.figure.Figure` with the Agg canvas directly: no pyplot,
no global backend switch, nothing shared between calls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from sbwsim.lockstep import Trace

#: (axis label, unit) of each state column, in ``STATE_FIELDS`` order.
STATE_AXES = (("sideslip β", "rad"), ("yaw rate γ", "rad/s"), ("steering angle δ", "rad"),
              ("steering rate δ̇", "rad/s"))
#: (axis label, unit) of each fault.
FAULT_AXES = {"yaw_rate_sensor": ("yaw-rate sensor fault", "rad/s"),
              "steering_angle_sensor": ("steering-angle sensor fault", "rad"),
              "cornering_stiffness": ("cornering stiffness ΔC_af", "N/rad"),
              "damping": ("damping ΔR_s", "N m s/rad")}
#: Shading colour of each non-ok fault state.
STATE_COLOURS = {FaultState.SUSPECTED: "tab:orange", FaultState.CONFIRMED: "tab:green",
                 FaultState.NOT_ISOLABLE: "tab:purple", FaultState.NOT_ESTIMABLE: "tab:gray"}
_DPI = 110


def _save(figure: Figure, path: Path) -> None:
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=_DPI)


def _shade_faults(axis, trace: Trace) -> None:
    for fault in trace.scenario.faults:
        axis.axvspan(fault.start_s, fault.end_s, color="0.9", zorder=0)


def plot_states(trace: Trace, path: Path) -> None:
    """Draw true vs estimated states (Fig. 6) to ``path``; injected faults shaded grey.

    Parameters
    ----------
    trace:
        The run to draw.
    path:
        Destination PNG file.
    """
    figure = Figure(figsize=(9, 8), layout="constrained")
    axes = figure.subplots(len(STATE_AXES), 1, sharex=True)
    for i, (axis, (label, unit)) in enumerate(zip(axes, STATE_AXES)):
        _shade_faults(axis, trace)
        axis.plot(trace.time_s, trace.true_state[:, i], color="black", lw=1.2, label="true")
        axis.plot(trace.time_s, trace.estimated_state[:, i], color="tab:red", lw=1.0, ls="--",
                  label="estimated")
        axis.set_ylabel(f"{label} [{unit}]")
        axis.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time [s]")
    figure.suptitle(f"{trace.scenario.name}: states, true vs estimated "
                    f"({trace.period_s * 1000:g} ms)")
    _save(figure, path)


def plotted_faults(trace: Trace) -> tuple[str, ...]:
    """Faults drawn in ``faults.png``: the injected ones, or all when none is injected."""
    injected = {fault.target for fault in trace.scenario.faults}
    return tuple(name for name in FAULT_NAMES if name in injected) or FAULT_NAMES


def plot_faults(trace: Trace, path: Path) -> None:
    """Draw true vs reconstructed fault per fault (Fig. 8/10/11) to ``path``.

    The ECU's state of that fault is shown as a coloured band behind the curves
    (orange suspected, green confirmed, purple not isolable, grey not estimable).

    Parameters
    ----------
    trace:
        The run to draw.
    path:
        Destination PNG file.
    """
    names = plotted_faults(trace)
    figure = Figure(figsize=(9, 2.4 * len(names) + 0.8), layout="constrained")
    axes = np.atleast_1d(figure.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0])
    seen: set[FaultState] = set()
    for axis, name in zip(axes, names):
        codes = trace.states[name]
        for state, colour in STATE_COLOURS.items():
            mask = codes == state
            if mask.any():
                seen.add(state)
                axis.fill_between(trace.time_s, 0.0, 1.0, where=mask, step="post", color=colour,
                                  alpha=0.18, lw=0, transform=axis.get_xaxis_transform())
        axis.plot(trace.time_s, trace.truth[name], color="black", lw=1.2, label="true")
        axis.plot(trace.time_s, trace.reconstructed[name], color="tab:red", lw=1.0, ls="--",
                  label="reconstructed")
        label, unit = FAULT_AXES[name]
        axis.set_ylabel(f"{label}\n[{unit}]")
        axis.grid(alpha=0.3)
    handles, _ = axes[0].get_legend_handles_labels()
    handles += [Patch(color=STATE_COLOURS[s], alpha=0.3, label=s.label) for s in sorted(seen)]
    axes[0].legend(handles=handles, loc="upper right", fontsize="small", ncol=2)
    axes[-1].set_xlabel("time [s]")
    figure.suptitle(f"{trace.scenario.name}: faults, true vs reconstructed "
                    f"({trace.period_s * 1000:g} ms)")
    _save(figure, path)
