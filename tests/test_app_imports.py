"""Import rules of the I/O shell (read with ``ast``): who may import ``can``, who may not."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHELL = ["sbwbus/clock.py", "sbwbus/runner.py", "sbwbus/bus.py", "sbwbus/busopen.py", "sbwbus/busload.py",
         "ecu/app.py", "ecu/inputs.py", "ecu/frames.py", "ecu/cli.py", "ecu/replay.py",
         "plant/app.py", "plant/cli.py", "sbwsim/buslockstep.py",
         "ecu/diag.py", "ecu/udstransport.py", "ecu/diagcli.py", "ecu/nvmstore.py"]


#: Modules allowed wide ``except Exception`` (how many): the call into python-can's drivers,
#: which raise anything (NameError, TypeError, ...) for "this bus cannot be opened here".
DRIVER_BOUNDARY = {"sbwbus/busopen.py": 2}


def roots(path: str) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse((ROOT / path).read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("path", [p for p in SHELL if p.startswith("sbwbus/")])
def test_sbwbus_imports_neither_ecu_plant_nor_numerics(path):
    assert not roots(path) & {"ecu", "plant", "sbwsim", "numpy", "scipy"}


@pytest.mark.parametrize("path", ["ecu/inputs.py", "ecu/frames.py", "sbwbus/clock.py",
                                  "sbwbus/runner.py", "sbwbus/busload.py"])
def test_state_machines_do_not_import_can(path):
    assert "can" not in roots(path)


def test_ecu_and_plant_never_import_each_other():
    for path in SHELL:
        if path.startswith("ecu/"):
            assert "plant" not in roots(path), path
        if path.startswith("plant/"):
            assert "ecu" not in roots(path), path


@pytest.mark.parametrize("path", SHELL)
def test_small_modules_without_blanket_excepts_or_sleeps(path):
    source = (ROOT / path).read_text()
    assert len(source.splitlines()) < 400
    assert "except:" not in source
    if path in DRIVER_BOUNDARY:
        # the wide catches at python-can's driver boundary: each marked and explained
        wide = [line for line in source.splitlines() if "except Exception" in line]
        assert len(wide) == DRIVER_BOUNDARY[path] and all("# noqa: BLE001" in line for line in wide), wide
    else:
        assert "except Exception" not in source
    assert "time.sleep" not in source
