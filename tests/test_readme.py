"""The README's generated parts match their sources."""

from pathlib import Path

from sbwbus.signaltable import readme_block, signal_table

README = Path(__file__).resolve().parent.parent / "README.md"


def test_signal_table_in_readme_is_generated_from_the_dbc():
    assert readme_block(README.read_text()) == signal_table()


def test_signal_table_lists_every_message_with_its_cycle_time():
    table = signal_table()
    for name in ("SasSteering", "YrsYawRate", "InsSideslip", "SasTorque", "InsSpeed", "EcuFaultStatus",
                 "EcuSensorFault", "EcuParamFault", "EcuVirtualSensors", "EcuHealth", "EcuRxErrors", "PlantTruth"):
        row = next(line for line in table.splitlines() if line.startswith(f"| {name} |"))
        assert "10 ms" in row
