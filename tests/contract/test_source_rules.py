"""Source rules that neither import-linter nor ruff can express.

The architecture (who imports whom: ``ecu`` and ``plant`` independent, ``sbwbus`` without
numerics, the numerical cores without bus, clock or I/O) is the ``[tool.importlinter]``
contracts in ``pyproject.toml``, checked by ``lint-imports``; bare excepts, blind
``except Exception``, star imports, ``time.sleep``, the global numpy RNG and dynamic imports are
ruff rules (E722, BLE001, F403, TID251, NPY002), checked by ``ruff check .``.  Both run in
``scripts/test`` before pytest; ``test_the_linters_pass`` runs them here too, so a plain
``pytest`` run cannot miss them.  What is left:

* the one place allowed wide ``except Exception`` catches, and how many
  (:data:`DRIVER_BOUNDARY`): ruff's ``noqa: BLE001`` could be added anywhere, this pins where;
* the size budgets of the I/O shell and of the plant's numerical modules.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PRODUCT_PACKAGES = ("ecu", "plant", "sbwbus", "sbwsim")

#: Modules allowed wide ``except Exception`` (how many): the call into python-can's drivers,
#: which raise anything (NameError, TypeError, ...) for "this bus cannot be opened here".
DRIVER_BOUNDARY = {"sbwbus/busopen.py": 2}

#: Size budgets [lines]: the I/O shell's modules stay small enough to read in one sitting.
SHELL_MAX_LINES = 400
SHELL = ["sbwbus/clock.py", "sbwbus/runner.py", "sbwbus/bus.py", "sbwbus/busopen.py", "sbwbus/busload.py",
         "ecu/app.py", "ecu/inputs.py", "ecu/frames.py", "ecu/cli.py", "ecu/replay.py",
         "plant/app.py", "plant/cli.py", "sbwsim/buslockstep.py",
         "ecu/diag.py", "ecu/udstransport.py", "ecu/diagcli.py", "ecu/nvmstore.py"]
PLANT_PURE_MAX_LINES = 300
PLANT_PURE = ["params", "dynamics", "sensors", "faults", "excitation", "speed", "limits", "scenario",
              "simulator"]

_WIDE = re.compile(r"except\s*(\(\s*)?(Exception|BaseException)\b")


def product_files() -> list[Path]:
    return sorted(path for package in PRODUCT_PACKAGES for path in (ROOT / package).rglob("*.py"))


def test_wide_excepts_only_at_the_driver_boundary():
    found = {}
    for path in product_files():
        lines = [line for line in path.read_text().splitlines() if _WIDE.search(line)]
        if lines:
            found[path.relative_to(ROOT).as_posix()] = lines
    assert {name: len(lines) for name, lines in found.items()} == DRIVER_BOUNDARY, found
    for name, lines in found.items():
        assert all("# noqa: BLE001" in line for line in lines), (name, lines)


def test_the_boundary_detector_sees_every_form():
    for line in ("except Exception:", "except Exception as error:", "except (Exception, KeyError):",
                 "except BaseException:"):
        assert _WIDE.search(line), line
    assert not _WIDE.search("except ExceptionGroup:") and not _WIDE.search("except ValueError:")


@pytest.mark.parametrize("path", SHELL)
def test_shell_modules_are_small(path):
    assert len((ROOT / path).read_text().splitlines()) < SHELL_MAX_LINES


@pytest.mark.parametrize("module", PLANT_PURE)
def test_plant_numerical_modules_are_small(module):
    assert len((ROOT / "plant" / f"{module}.py").read_text().splitlines()) < PLANT_PURE_MAX_LINES


def _tool(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    assert found, f"{name} is not installed (pip install -e '.[test]')"
    return found


@pytest.mark.parametrize("command", [["lint-imports"], ["ruff", "check", "."]])
def test_the_linters_pass(command):
    result = subprocess.run([_tool(command[0]), *command[1:]], cwd=ROOT, capture_output=True, text=True,
                            timeout=300, check=False)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
