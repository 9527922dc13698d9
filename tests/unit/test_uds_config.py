"""The UDS configuration file, the CLI's diagnostic flags and the DBC's diagnostic messages."""

from __future__ import annotations

import cantools
import pytest

from ecu.diag import default_nvm_path
from ecu.uds.config import UdsAddresses, load_uds_settings
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH, is_diagnostic
from sbwbus.errors import ConfigError

SECRET_HEX = "00112233445566778899aabbccddeeff"


def write(tmp_path, text):
    path = tmp_path / "uds.toml"
    path.write_text(text)
    return path


def test_the_dbc_documents_the_default_diagnostic_ids_and_the_loader_leaves_them_out():
    raw = cantools.database.load_file(DEFAULT_DBC_PATH, strict=True)
    diagnostic = {m.name: m for m in raw.messages if is_diagnostic(m)}
    defaults = UdsAddresses()
    assert diagnostic["DiagPhysicalRequest"].frame_id == defaults.physical_request_id == 0x7E0
    assert diagnostic["DiagFunctionalRequest"].frame_id == defaults.functional_request_id == 0x7DF
    assert diagnostic["DiagPhysicalResponse"].frame_id == defaults.response_id == 0x7E8
    assert diagnostic["DiagPhysicalResponse"].senders == ["SBW_ECU"]
    codec = load_database(DEFAULT_DBC_PATH)
    assert not defaults.all_ids & set(codec.by_frame_id)


def test_a_diagnostic_message_still_needs_dlc_8(tmp_path):
    text = DEFAULT_DBC_PATH.read_text().replace("BO_ 2016 DiagPhysicalRequest: 8 TESTER",
                                                 "BO_ 2016 DiagPhysicalRequest: 4 TESTER")
    text = text.replace("SG_ DiagPhysicalRequestData : 0|64@1+", "SG_ DiagPhysicalRequestData : 0|32@1+")
    path = tmp_path / "bad.dbc"
    path.write_text(text)
    with pytest.raises(ConfigError, match="DiagPhysicalRequest.*DLC must be 8"):
        load_database(path)


def test_settings_from_a_file(tmp_path):
    settings = load_uds_settings(write(tmp_path, f'[uds]\nsecret_hex = "{SECRET_HEX}"\nvin = "WVWZZZ1JZXW000001"\n'
                                                 'physical_request_id = 0x600\nresponse_id = 0x608\n'))
    assert settings.secret == bytes.fromhex(SECRET_HEX)
    assert settings.identification.vin == "WVWZZZ1JZXW000001"
    assert settings.addresses == UdsAddresses(0x600, 0x608, 0x7DF)
    assert SECRET_HEX not in repr(settings)


@pytest.mark.parametrize("text, message", [
    ('[uds]\nsecret_hex = "0011"\n', "2 bytes, at least 16"),
    ('[uds]\nsecret_hex = "zz"\n', "hexadecimal"),
    ('[uds]\nsecret_hex = 12\n', "hexadecimal"),
    ('[uds]\nsecret = "x"\n', "unknown key uds.secret"),
    ('[other]\n', r"unknown section \[other\]"),
    ('[uds]\nvin = "WVWZZZ1JZXW00000I"\n', "uds.vin"),
    ('[uds]\nresponse_id = 0x7E0\n', "must be distinct"),
    ('[uds]\nresponse_id = 0x800\n', "11-bit"),
    ('[uds\n', "not valid TOML"),
])
def test_bad_settings_are_one_line_config_errors(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message) as error:
        load_uds_settings(write(tmp_path, text))
    assert "\n" not in str(error.value) and "uds.toml" in str(error.value)


def test_missing_file_and_defaults(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_uds_settings(tmp_path / "absent.toml")
    assert load_uds_settings(None).secret is None


def test_default_nvm_path_follows_xdg_state_home(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert default_nvm_path() == tmp_path / "sbw-fdi" / "nvm.bin"
    monkeypatch.setenv("XDG_STATE_HOME", "relative")
    assert default_nvm_path().parts[-4:] == (".local", "state", "sbw-fdi", "nvm.bin")


# ------------------------------------------------------------------ sbw-ecu's diagnostic flags

import uuid  # noqa: E402

import can  # noqa: E402

from ecu.cli import main  # noqa: E402
from ecu.uds.nvm import decode  # noqa: E402
from sbwbus.clock import FakeClock  # noqa: E402


def run_ecu(*flags: str) -> int:
    return main(["-i", "virtual", "-c", f"test-uds-cli-{uuid.uuid4().hex}", "--duration", "0.05", *flags],
                clock=FakeClock())


@pytest.mark.parametrize("flags, expected", [
    (("--uds-request-id", "0x800"), "11-bit CAN ID"),
    (("--uds-request-id", "0x7E8"), "must be distinct"),
    (("--nvm-min-interval", "nan"), "--nvm-min-interval"),
    (("--uds-config", "/nonexistent/uds.toml"), "UDS configuration file not found"),
])
def test_bad_diagnostic_flags_exit_2_with_one_line(flags, expected, capsys):
    assert run_ecu(*flags) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sbw-ecu: error: ") and expected in err[0], err


def test_a_corrupt_fault_memory_is_one_line_kept_aside_and_the_ecu_runs(tmp_path, capsys):
    nvm = tmp_path / "nvm.bin"
    nvm.write_bytes(b"SBW-NVM\n" + bytes(40))
    config = write(tmp_path, f'[uds]\nsecret_hex = "{SECRET_HEX}"\n')
    assert run_ecu("--nvm", str(nvm), "--uds-config", str(config)) == 0
    err = capsys.readouterr().err
    refused = [line for line in err.splitlines() if "refused" in line]
    assert len(refused) == 1 and "kept as" in refused[0], err
    assert (tmp_path / "nvm.bin.bad").read_bytes() == b"SBW-NVM\n" + bytes(40)
    assert SECRET_HEX not in err and "secret=configured" in err
    image = decode(nvm.read_bytes())                       # written at the stop
    nvm_record = next(r for r in image.dtcs if r.number == 0x5A1044)
    assert nvm_record.status & 0x09 == 0x09 and nvm_record.occurrences == 1


def test_no_uds_sends_only_the_cyclic_frames_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    channel = f"test-uds-cli-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as tester:
        assert main(["-i", "virtual", "-c", channel, "--duration", "0.03", "--no-uds"], clock=FakeClock()) == 0
        frames = {tester.recv(timeout=0).arbitration_id for _ in range(18)}   # 3 ticks x 6 messages
    assert frames == {0x200, 0x201, 0x202, 0x203, 0x210, 0x211}
    assert not (tmp_path / "sbw-fdi").exists()
    assert run_ecu() == 0
    assert (tmp_path / "sbw-fdi" / "nvm.bin").is_file()        # the default path
