"""The diagnostic node measures its own CPU time per period (``cpu_timer``, ``StepCost``): the
figure the VM tier asserts against the period budget (tests/system/test_vcan_uds.py)."""

from __future__ import annotations

import re

from ecu.diag import StepCost
from tests.udsbench import Bench


class SteppingTimer:
    """A fake CPU clock: every call advances it by ``step_s`` (so a step costs 1 tick per read)."""

    def __init__(self, step_s: float) -> None:
        self.now_s = 0.0
        self.step_s = step_s

    def __call__(self) -> float:
        self.now_s += self.step_s
        return self.now_s


def test_step_cost_keeps_the_worst_step_and_the_services_of_the_worst_request_step():
    cost = StepCost()
    cost.record(0.002, ())                       # the worst step served no request
    cost.record(0.0005, (0x3E,))
    cost.record(0.0009, (0x19, 0x22))
    cost.record(0.0007, (0x14,))
    assert (cost.steps, cost.request_steps) == (4, 3)
    assert cost.worst_s == 0.002 and cost.worst_request_s == 0.0009
    assert cost.worst_services == (0x19, 0x22)
    fields = dict(re.findall(r"(\w+)=(-?\d+)", cost.summary()))
    assert fields == {"uds_steps": "4", "uds_request_steps": "3", "uds_worst_step": "2000",
                      "uds_worst_request_step": "900"}
    assert "(services 19 22)" in cost.summary()


def test_the_node_times_each_period_with_the_injected_cpu_timer(tmp_path):
    timer = SteppingTimer(0.0001)
    bench = Bench(tmp_path / "nvm.bin", cpu_timer=timer)
    try:
        bench.run(0.3)
        idle_steps = bench.diag.cost.steps
        assert idle_steps == bench.k and bench.diag.cost.request_steps == 0
        assert bench.request(b"\x3e\x00")[0] == b"\x7e\x00"
        cost = bench.diag.cost
        assert cost.request_steps == 1 and cost.worst_services == (0x3E,)
        assert cost.steps == bench.k
        assert abs(cost.worst_request_s - timer.step_s) < 1e-12      # two reads per step
    finally:
        bench.close()


def test_without_a_cpu_timer_nothing_is_measured(tmp_path):
    bench = Bench(tmp_path / "nvm.bin")
    try:
        bench.run(0.1)
        assert bench.diag.cost == StepCost()
    finally:
        bench.close()
