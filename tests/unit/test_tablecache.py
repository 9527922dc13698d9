"""ecu.tablecache: the speed tables on disk, and ``sbw-ecu``'s use of them.

Real files in real directories: a round trip to the bit, a key that moves with every value
of the calibration, damaged and foreign files rebuilt, directories that cannot be written.
"""

from __future__ import annotations

import dataclasses
import io
import os
import subprocess
import sys
import uuid
import zipfile
from pathlib import Path

import can
import can.util
import numpy as np
import pytest

from ecu import tablecache
from ecu.calibration import load_calibration
from ecu.cli import main
from ecu.fdi import tables as fdi_tables
from ecu.fdi.tables import speed_tables, to_arrays
from ecu.tablecache import (KEY_ARRAY, cache_key, cache_path, calibration_content, default_cache_dir,
                            load_or_build, read_tables)
from sbwbus.clock import FakeClock

CAL = load_calibration()


def _same_bits(first, second) -> None:
    """Two SpeedTables hold the same arrays, to the bit."""
    a, b = to_arrays(first), to_arrays(second)
    assert sorted(a) == sorted(b)
    for name in a:
        assert (a[name].dtype, a[name].shape, a[name].tobytes()) == (b[name].dtype, b[name].shape,
                                                                     b[name].tobytes()), name


@pytest.fixture
def warm(tmp_path):
    """A cache directory holding the shipped calibration's tables; returns (directory, file)."""
    result = load_or_build(CAL, tmp_path)
    assert result.saved and not result.loaded and result.problems == ()
    return tmp_path, result.path


# ------------------------------------------------------------------------------ round trip

def test_second_load_reads_the_file_and_is_equal_to_the_bit(warm):
    directory, path = warm
    assert path == cache_path(directory, cache_key(CAL)) and path.is_file()
    again = load_or_build(CAL, directory)
    assert again.loaded and not again.saved and again.problems == () and again.path == path
    assert again.tables is not speed_tables(CAL)
    _same_bits(again.tables, speed_tables(CAL))
    assert "loaded from" in again.describe() and str(path) in again.describe()


def test_the_file_is_numpy_arrays_only_with_its_key_inside(warm):
    _, path = warm
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    assert sorted(names) == sorted(f"{name}.npy" for name in (*fdi_tables.ARRAY_NAMES, KEY_ARRAY))
    with np.load(path, allow_pickle=False) as data:
        assert str(data[KEY_ARRAY]) == cache_key(CAL)
        assert {data[name].dtype.kind for name in data.files} <= {"f", "b", "U"}


def test_no_temporary_file_is_left(warm):
    directory, path = warm
    assert sorted(directory.iterdir()) == [path]


def test_no_cache_builds_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    result = load_or_build(CAL, None)
    assert not result.loaded and not result.saved and result.path is None
    assert result.describe().endswith("not cached")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------- key

def _every_value_changed(calibration):
    """(name, calibration) with one value moved by one ulp, for every value of every section."""
    for section in dataclasses.fields(calibration):
        if section.name == "source":
            continue
        part = getattr(calibration, section.name)
        for field in dataclasses.fields(part):
            value = getattr(part, field.name)
            if isinstance(value, tuple):
                moved = (float(np.nextafter(value[0], np.inf)),) + value[1:]
            else:
                moved = float(np.nextafter(value, np.inf))
            yield (f"{section.name}.{field.name}",
                   dataclasses.replace(calibration, **{section.name: dataclasses.replace(part, **{field.name: moved})}))


def test_key_changes_with_any_calibration_value():
    base = cache_key(CAL)
    keys = {name: cache_key(changed) for name, changed in _every_value_changed(CAL)}
    assert len(keys) == sum(len(dataclasses.fields(getattr(CAL, s.name)))
                            for s in dataclasses.fields(CAL) if s.name != "source") > 40
    assert base not in keys.values()
    assert len(set(keys.values())) == len(keys)


def test_key_changes_with_the_last_element_of_a_vector():
    poles = CAL.observer.poles_rad_per_s
    moved = dataclasses.replace(CAL.observer, poles_rad_per_s=poles[:-1] + (float(np.nextafter(poles[-1], 0)),))
    assert cache_key(dataclasses.replace(CAL, observer=moved)) != cache_key(CAL)


def test_key_ignores_the_file_the_calibration_came_from():
    assert cache_key(dataclasses.replace(CAL, source="/elsewhere/copy.toml")) == cache_key(CAL)
    assert "calibration.toml" not in calibration_content(CAL)


def test_key_changes_with_the_format_version(monkeypatch):
    base = cache_key(CAL)
    monkeypatch.setattr(fdi_tables, "FORMAT_VERSION", fdi_tables.FORMAT_VERSION + 1)
    assert cache_key(CAL) != base


def test_key_is_stable_across_processes():
    """The same calibration gives the same file in the next process (a hash, not id() or a salt)."""
    script = ("from ecu.calibration import load_calibration; from ecu.tablecache import cache_key; "
              "print(cache_key(load_calibration()))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip() == cache_key(CAL)


def test_a_file_of_another_calibration_under_this_name_is_foreign(warm):
    directory, path = warm
    other = dataclasses.replace(CAL, vehicle=dataclasses.replace(CAL.vehicle, mass_kg=300.0))
    other_path = cache_path(directory, cache_key(other))
    other_path.write_bytes(path.read_bytes())                # right layout, wrong key inside
    with pytest.raises(ValueError, match=r"key '.{16}'\.\.\. .* is not the expected"):
        read_tables(other_path, cache_key(other), other)
    result = load_or_build(other, directory)
    assert not result.loaded and result.saved and len(result.problems) == 1
    assert str(other_path) in result.problems[0] and "is not the expected" in result.problems[0]
    assert load_or_build(other, directory).loaded


# ---------------------------------------------------------------------- damaged files

def _npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


DAMAGE = {
    "empty": lambda good, key: b"",
    "text": lambda good, key: b"not a cache file\n",
    "truncated": lambda good, key: good[: len(good) // 2],
    "flipped byte": lambda good, key: good[:5000] + bytes([good[5000] ^ 0x40]) + good[5001:],
    "single array": lambda good, key: _npy_bytes(),
    "pickled object": lambda good, key: _npz_bytes(**{KEY_ARRAY: np.array(key), "speeds": np.array([object()])}),
    "array missing": lambda good, key: _npz_bytes(**{KEY_ARRAY: np.array(key)}),
    "no key": lambda good, key: _npz_bytes(**to_arrays(speed_tables(CAL))),
    "key of wrong type": lambda good, key: _npz_bytes(**to_arrays(speed_tables(CAL)), **{KEY_ARRAY: np.arange(3)}),
}


def _npy_bytes() -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.arange(4.0))
    return buffer.getvalue()


@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_file_is_reported_in_one_line_and_rebuilt(warm, damage):
    directory, path = warm
    key = cache_key(CAL)
    path.write_bytes(DAMAGE[damage](path.read_bytes(), key))
    result = load_or_build(CAL, directory)
    assert not result.loaded and result.saved
    assert len(result.problems) == 1 and "\n" not in result.problems[0]
    assert result.problems[0].startswith(f"table cache {path} ignored and rebuilt: ")
    _same_bits(result.tables, speed_tables(CAL))
    again = load_or_build(CAL, directory)                  # the file was rewritten whole
    assert again.loaded and again.problems == ()


def test_no_damage_of_the_file_crashes_the_load(warm):
    """Truncations and flipped bytes all over the file: always a rebuild or a good load."""
    directory, path = warm
    good = path.read_bytes()
    rng = np.random.default_rng(7)
    variants = [good[:int(cut)] for cut in np.linspace(0, len(good) - 1, 12)]
    for offset in rng.integers(0, len(good), 24):
        variants.append(good[:offset] + bytes([good[offset] ^ int(rng.integers(1, 256))]) + good[offset + 1:])
    outcomes = {"loaded": 0, "rebuilt": 0}
    for data in variants:
        path.write_bytes(data)
        result = load_or_build(CAL, directory)
        _same_bits(result.tables, speed_tables(CAL))
        outcomes["loaded" if result.loaded else "rebuilt"] += 1
        assert result.loaded or len(result.problems) == 1
    assert outcomes["rebuilt"] >= 12          # every truncation at least


def test_a_directory_in_place_of_the_file_is_reported(warm):
    directory, path = warm
    path.unlink()
    path.mkdir()
    result = load_or_build(CAL, directory)
    assert not result.loaded and not result.saved and len(result.problems) == 2
    assert "ignored and rebuilt: IsADirectoryError" in result.problems[0]
    assert "cannot be written" in result.problems[1]
    assert sorted(p.name for p in directory.iterdir()) == [path.name]      # no temporary file left
    _same_bits(result.tables, speed_tables(CAL))


# ------------------------------------------------------------------ unwritable directories

def test_a_cache_dir_under_a_file_still_runs(tmp_path):
    blocker = tmp_path / "not-a-dir"
    blocker.write_text("")
    result = load_or_build(CAL, blocker / "sbw-fdi")
    assert not result.loaded and not result.saved and len(result.problems) == 1
    assert result.problems[0].startswith(f"table cache {blocker / 'sbw-fdi'} cannot be written, tables not cached: ")
    _same_bits(result.tables, speed_tables(CAL))


def test_a_read_only_file_system_directory_still_runs():
    """/proc/self exists and takes no new file, for root too."""
    result = load_or_build(CAL, Path("/proc/self"))
    assert not result.loaded and not result.saved and len(result.problems) == 1
    assert "/proc/self cannot be written" in result.problems[0]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a directory without write permission")
def test_a_directory_without_write_permission_still_runs(tmp_path):
    directory = tmp_path / "ro"
    directory.mkdir(mode=0o500)
    try:
        result = load_or_build(CAL, directory)
    finally:
        directory.chmod(0o700)
    assert not result.saved and "cannot be written" in result.problems[0]


def test_a_warm_cache_in_a_read_only_directory_loads(warm):
    directory, _ = warm
    directory.chmod(0o500)
    try:
        result = load_or_build(CAL, directory)
    finally:
        directory.chmod(0o700)
    assert result.loaded and result.problems == ()


# --------------------------------------------------------------------------- where

def test_default_dir_is_xdg_cache_home_when_absolute(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "sbw-fdi"


@pytest.mark.parametrize("value", [None, "", "relative/cache"])
def test_default_dir_is_home_cache_otherwise(monkeypatch, tmp_path, value):
    monkeypatch.setenv("HOME", str(tmp_path))
    if value is None:
        monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    else:
        monkeypatch.setenv("XDG_CACHE_HOME", value)
    assert default_cache_dir() == tmp_path / ".cache" / "sbw-fdi"


def test_the_cache_module_reads_no_other_environment_variable():
    source = Path(tablecache.__file__).read_text()
    assert source.count("os.environ") == 1 and 'os.environ.get("XDG_CACHE_HOME"' in source
    assert "getenv" not in source


# ------------------------------------------------------------------------------- sbw-ecu

@pytest.fixture
def isolated(monkeypatch, tmp_path):
    """No host CAN configuration; XDG_CACHE_HOME in tmp_path."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "can.conf")])
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    return tmp_path


def _run_ecu(*flags: str) -> int:
    channel = f"test-tablecache-{uuid.uuid4().hex}"
    return main(["-i", "virtual", "-c", channel, "--duration", "0.02", *flags], clock=FakeClock())


def test_sbw_ecu_builds_then_loads_from_the_default_dir(isolated, capsys):
    assert _run_ecu() == 0
    first = capsys.readouterr().err
    path = cache_path(isolated / "xdg" / "sbw-fdi", cache_key(CAL))
    assert "sbw-ecu: speed tables built in " in first and f"saved to {path}" in first
    assert _run_ecu() == 0
    assert f"sbw-ecu: speed tables loaded from {path} in " in capsys.readouterr().err


def test_sbw_ecu_table_cache_flag_names_the_dir(isolated, capsys):
    directory = isolated / "mine"
    assert _run_ecu("--table-cache", str(directory)) == 0
    assert f"saved to {cache_path(directory, cache_key(CAL))}" in capsys.readouterr().err
    assert not (isolated / "xdg").exists()


def test_sbw_ecu_no_table_cache_writes_nothing(isolated, capsys):
    assert _run_ecu("--no-table-cache") == 0
    err = capsys.readouterr().err
    assert "sbw-ecu: speed tables built in" in err and err.count(", not cached") == 1
    assert not (isolated / "xdg").exists()


def test_sbw_ecu_with_a_corrupt_cache_warns_in_one_line_and_runs(isolated, capsys):
    directory = isolated / "xdg" / "sbw-fdi"
    directory.mkdir(parents=True)
    path = cache_path(directory, cache_key(CAL))
    path.write_bytes(b"garbage")
    assert _run_ecu() == 0
    warnings = [line for line in capsys.readouterr().err.splitlines() if "warning: table cache" in line]
    assert warnings == [f"sbw-ecu: warning: table cache {path} ignored and rebuilt: ValueError: This file contains "
                        f"pickled (object) data. If you trust the file you can load it unsafely using the "
                        f"`allow_pickle=` keyword argument or `pickle.load()`."]


def test_sbw_ecu_with_an_unwritable_cache_dir_warns_and_runs(isolated, capsys):
    assert _run_ecu("--table-cache", "/proc/self") == 0
    err = capsys.readouterr().err
    assert "sbw-ecu: warning: table cache /proc/self cannot be written, tables not cached: " in err
    assert "stopped: ticks=2" in err


def test_sbw_ecu_table_cache_flags_exclude_each_other(isolated, capsys):
    assert _run_ecu("--table-cache", "x", "--no-table-cache") == 2
    assert "not allowed with argument" in capsys.readouterr().err
