"""The plan of :mod:`benchmarks.rates`: the declared values swept, the fault-free and fault runs of
each, and their expansion into :class:`RunSpec` (full or ``--quick``)."""

from __future__ import annotations

import dataclasses

PERIOD_S = 0.01
FA, MI = "false_alarm", "mis_isolation"
#: Declared rates swept [1/h] and probabilities; the calibration's own value is always added.
FA_SWEEP = (1.0, 1e2, 1e3, 1e4, 1e5)
MI_SWEEP = (0.1, 0.03, 0.01, 0.001)
FAULT_FREE_SCENARIOS = ("no-fault-60s", "random-steer-no-fault", "no-fault-mismatch")
MISMATCH_BASE = "no-fault-60s"
MISMATCH_SPEEDS = (5.0, 10.0, 15.0)
MISMATCH_FRACTION = 0.05
MI_SCENARIOS = ("yaw-rate-step", "steering-angle-step", "paper-fig8", "damping-step", "random-steer-caf",
                "caf-piecewise", "yaw-rate-step-v15", "damping-step-v12", "intermittent-yaw-rate",
                "paper-fig9-11")
QUICK_MI_SCENARIOS = ("yaw-rate-step", "paper-fig8", "paper-fig9-11")
#: Episodes and events kept per run record in the JSON (the counts are always complete).
KEEP_EVENTS = 10


@dataclasses.dataclass(frozen=True)
class FaultFreeRows:
    """The fault-free runs of one declared false-alarm rate (durations None = the scenario's own)."""

    shipped_seeds: tuple[int, ...]
    shipped_duration_s: float | None
    mismatch_seeds: tuple[int, ...]
    mismatch_stride: int               # every n-th (speed, sign pattern) configuration, speed-major
    mismatch_duration_s: float


@dataclasses.dataclass(frozen=True)
class Plan:
    """What one mode runs (seeds are explicit tuples)."""

    quick: bool
    fa_declared: tuple[float, ...]
    mi_declared: tuple[float, ...]
    product_fa: float
    product_mi: float
    fa_product: FaultFreeRows          # the row at the calibration's false_alarms_per_hour
    fa_other: FaultFreeRows            # every other declared rate (a subset of the product's runs)
    mi_scenarios: tuple[str, ...]
    mi_seeds: tuple[int, ...]
    fault_free_scenarios: tuple[str, ...] = FAULT_FREE_SCENARIOS
    mismatch_speeds: tuple[float, ...] = MISMATCH_SPEEDS


def with_product(sweep: tuple[float, ...], product: float) -> tuple[float, ...]:
    """``sweep`` plus the calibration's value (if missing), in the sweep's order, product first if added."""
    return sweep if product in sweep else (product, *sweep)


def make_plan(quick: bool, product_fa: float, product_mi: float) -> Plan:
    """The full or the quick plan around the calibration's declared values.

    Sized on a measured 0.15 CPU-s per simulated second (10 ms, one core; 0.4 s wall on the shared
    2-core machine): the full plan is 2.5 simulated hours (about 30 min), the quick one 15 simulated
    minutes (about 3 min).
    """
    fa, mi = with_product(FA_SWEEP, product_fa), with_product(MI_SWEEP, product_mi)
    if quick:
        rows = FaultFreeRows(shipped_seeds=(1,), shipped_duration_s=20.0, mismatch_seeds=(1,),
                             mismatch_stride=12, mismatch_duration_s=20.0)
        return Plan(True, fa, mi, product_fa, product_mi, rows, rows,
                    mi_scenarios=QUICK_MI_SCENARIOS, mi_seeds=(1,))
    return Plan(False, fa, mi, product_fa, product_mi,
                fa_product=FaultFreeRows(shipped_seeds=(1, 2), shipped_duration_s=None, mismatch_seeds=(1,),
                                         mismatch_stride=1, mismatch_duration_s=60.0),
                fa_other=FaultFreeRows(shipped_seeds=(1,), shipped_duration_s=None, mismatch_seeds=(1,),
                                       mismatch_stride=3, mismatch_duration_s=20.0),
                mi_scenarios=MI_SCENARIOS, mi_seeds=tuple(range(1, 6)))


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One simulation: a shipped ``scenario`` (or the mismatch base at ``speed`` / sign ``pattern``)."""

    study: str                       # FA or MI
    declared: float                  # the overridden declared rate / probability
    scenario: str
    seed: int
    duration_s: float | None = None
    speed_m_per_s: float | None = None
    pattern: int | None = None       # index into plant.scenario.sign_patterns(MISMATCH_FRACTION)

    @property
    def source(self) -> str:
        return "mismatch" if self.pattern is not None else "shipped"

    @property
    def label(self) -> str:
        text = self.scenario
        if self.pattern is not None:
            text += f"@{self.speed_m_per_s:g}m/s-p{self.pattern:02d}"
        return f"{text}#{self.seed}"


def mismatch_configs(speeds: tuple[float, ...] = MISMATCH_SPEEDS, patterns: int = 16) -> list[tuple[float, int]]:
    """The (speed, sign pattern) grid, speed-major."""
    return [(speed, pattern) for speed in speeds for pattern in range(patterns)]


def expand(plan: Plan) -> list[RunSpec]:
    """Every run of ``plan``: per declared false-alarm rate the fault-free set, per declared
    mis-isolation probability the fault scenarios x seeds.  In the full plan the product's
    false-alarm row gets all mismatch configurations and more seeds; the other rows share one
    subset of them, so all rows see common noise."""
    specs = []
    grid = mismatch_configs(plan.mismatch_speeds)
    for declared in plan.fa_declared:
        rows = plan.fa_product if declared == plan.product_fa else plan.fa_other
        for seed in rows.shipped_seeds:
            for name in plan.fault_free_scenarios:
                specs.append(RunSpec(FA, declared, name, seed, rows.shipped_duration_s))
        for seed in rows.mismatch_seeds:
            for speed, pattern in grid[::rows.mismatch_stride]:
                specs.append(RunSpec(FA, declared, MISMATCH_BASE, seed, rows.mismatch_duration_s, speed, pattern))
    for declared in plan.mi_declared:
        for seed in plan.mi_seeds:
            for name in plan.mi_scenarios:
                specs.append(RunSpec(MI, declared, name, seed))
    return specs

