"""Every main shares one shell (sbwbus.shell.run_main): ``--help`` is exit 0 with the usage on
stdout, a bad flag exit 2 with one line ``PROG: error: command line: ...`` on stderr."""

from __future__ import annotations

import pytest

import ecu.cli
import plant.cli
from benchmarks import rates, speedtable
from benchmarks import run as benchmarks_run
from sbwsim import campaign, quality
from sbwsim import cli as sim_cli

MAINS = [("sbw-ecu", ecu.cli.main), ("sbw-plant", plant.cli.main), ("sbw-sim", sim_cli.main),
         ("sbw-campaign", campaign.main), ("sbw-quality", quality.main),
         ("python -m benchmarks.run", benchmarks_run.main), ("python -m benchmarks.rates", rates.main),
         ("python -m benchmarks.speedtable", speedtable.main)]
IDS = [prog.split()[-1] for prog, _ in MAINS]


@pytest.mark.parametrize("prog, main", MAINS, ids=IDS)
def test_help_exits_0_with_the_usage_on_stdout(prog, main, capsys):
    assert main(["--help"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith(f"usage: {prog} ") and not captured.err


@pytest.mark.parametrize("prog, main", MAINS, ids=IDS)
def test_a_bad_flag_is_exit_2_and_one_line(prog, main, capsys):
    assert main(["--frobnicate"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: command line: "), captured.err
    assert "--frobnicate" in lines[0] or "required" in lines[0]
    assert not captured.out
