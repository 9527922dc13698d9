"""ecu.uds is pure except ecu.uds.nvmfile, and the README's UDS tables are generated (read with ast)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from ecu.uds.dtctable import DID_BEGIN, DID_END, DTC_BEGIN, DTC_END, did_table, dtc_table, readme_block, updated

ROOT = Path(__file__).resolve().parents[2]
UDS = sorted((ROOT / "ecu" / "uds").glob("*.py"))
IO_MODULES = {"nvmfile.py"}
FORBIDDEN = {"can", "isotp", "time", "logging", "random", "socket", "threading", "os", "subprocess", "secrets"}


def imported_roots(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            names |= {base} | {f"{base}.{alias.name}" for alias in node.names}
    return names


@pytest.mark.parametrize("path", [p for p in UDS if p.name not in IO_MODULES], ids=lambda p: p.name)
def test_pure_modules_import_no_io_clock_or_randomness(path):
    names = imported_roots(path)
    assert not {name.split(".")[0] for name in names} & FORBIDDEN, sorted(names)
    assert not any(name.startswith("ecu.uds.nvmfile") for name in names)
    source = path.read_text()
    assert "except Exception" not in source and "except:" not in source
    assert len(source.splitlines()) < 400


def test_the_io_module_is_the_only_one_importing_os():
    assert "os" in imported_roots(ROOT / "ecu" / "uds" / "nvmfile.py")


def test_readme_dtc_and_did_tables_are_generated():
    text = (ROOT / "README.md").read_text()
    assert readme_block(text, DTC_BEGIN, DTC_END) == dtc_table()
    assert readme_block(text, DID_BEGIN, DID_END) == did_table()
    assert updated(text) == text
