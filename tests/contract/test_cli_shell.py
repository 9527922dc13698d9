"""Every main shares one shell (sbwbus.shell.run_main): ``--help`` is exit 0 with the usage on
stdout, a bad flag exit 2 with one line ``PROG: error: command line: ...`` on stderr.

:data:`MAINS` lists every main of the project; :func:`test_every_main_is_in_mains` finds them in
the source (a top-level ``def main(`` or an ``if __name__ == "__main__":`` block in ``ecu``,
``plant``, ``sbwbus``, ``sbwsim`` or ``benchmarks``, and the ``[project.scripts]``), so a new main
cannot skip the shell.  Only ``--help`` and a bad flag are run: no main does any work for them.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

import ecu.cli
import ecu.uds.dtctable
import ecu.warmup
import plant.cli
import sbwbus.signaltable
from benchmarks import (campaignscale, corestep, kernel_mutation, memory, mutation, plantperiod, rates, replayio,
                        speedtable, startup, udscycle)
from benchmarks import run as benchmarks_run
from sbwsim import campaign, campaignreport, closedloop, quality, qualityreport, virtualsensors
from sbwsim import cli as sim_cli

ROOT = Path(__file__).resolve().parents[2]
#: Where the mains live (``tests`` and ``scripts`` have their own).
PACKAGES = ("ecu", "plant", "sbwbus", "sbwsim", "benchmarks")

MAINS = [("sbw-ecu", ecu.cli.main), ("sbw-plant", plant.cli.main), ("sbw-sim", sim_cli.main),
         ("sbw-campaign", campaign.main), ("sbw-quality", quality.main),
         ("python -m ecu.warmup", ecu.warmup.main), ("python -m ecu.uds.dtctable", ecu.uds.dtctable.main),
         ("python -m sbwbus.signaltable", sbwbus.signaltable.main),
         ("python -m sbwsim.closedloop", closedloop.main), ("python -m sbwsim.campaignreport", campaignreport.main),
         ("python -m sbwsim.qualityreport", qualityreport.main),
         ("python -m sbwsim.virtualsensors", virtualsensors.main),
         ("python -m benchmarks.run", benchmarks_run.main), ("python -m benchmarks.rates", rates.main),
         ("python -m benchmarks.speedtable", speedtable.main), ("python -m benchmarks.udscycle", udscycle.main),
         ("python -m benchmarks.memory", memory.main), ("python -m benchmarks.replayio", replayio.main),
         ("python -m benchmarks.startup", startup.main), ("python -m benchmarks.campaignscale", campaignscale.main),
         ("python -m benchmarks.plantperiod", plantperiod.main), ("python -m benchmarks.corestep", corestep.main),
         ("python -m benchmarks.mutation", mutation.main),
         ("python -m benchmarks.kernel_mutation", kernel_mutation.main)]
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


def _modules_with_a_main() -> set[str]:
    """The modules of :data:`PACKAGES` with a top-level ``def main(`` or a ``__main__`` block."""
    found = set()
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            if re.search(r"^def main\(", text, re.M) or re.search(r"^if __name__ == .__main__.:", text, re.M):
                module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
                found.add(module.removesuffix(".__main__"))
    return found


def _scripts() -> dict[str, str]:
    """``[project.scripts]`` of pyproject.toml: command -> ``module:function``."""
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["scripts"]


def test_every_main_is_in_mains():
    listed = {main.__module__ for _, main in MAINS}
    entry_points = {target.split(":")[0] for target in _scripts().values()}
    assert "benchmarks.corestep" in _modules_with_a_main()          # the scan finds mains at all
    missing = (_modules_with_a_main() | entry_points) - listed
    assert not missing, f"mains not on the shared shell's test (add them to MAINS): {sorted(missing)}"


@pytest.mark.parametrize("prog, main", MAINS, ids=IDS)
def test_a_main_is_named_as_it_is_run(prog, main):
    """``python -m MODULE`` for a module, the command's name for an entry point."""
    if prog.startswith("python -m "):
        assert prog == f"python -m {main.__module__}"
    else:
        assert _scripts()[prog] == f"{main.__module__}:{main.__name__}"
