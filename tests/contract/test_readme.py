"""The README's generated parts match their sources."""

from pathlib import Path

from sbwbus.signaltable import readme_block, signal_table
from sbwsim import virtualsensors

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
#: the sbw-quality report the README quotes for the virtual sensors
VIRTUAL_REPORT = "docs/quality/virtual-sensors-10ms.json"


def test_signal_table_in_readme_is_generated_from_the_dbc():
    assert readme_block(README.read_text()) == signal_table()


def test_signal_table_lists_every_message_with_its_cycle_time():
    table = signal_table()
    for name in ("SasSteering", "YrsYawRate", "InsSideslip", "SasTorque", "InsSpeed", "EcuFaultStatus",
                 "EcuSensorFault", "EcuParamFault", "EcuVirtualSensors", "EcuHealth", "EcuRxErrors", "PlantTruth"):
        row = next(line for line in table.splitlines() if line.startswith(f"| {name} |"))
        assert "10 ms" in row


def test_virtual_sensor_block_is_rendered_from_its_report(monkeypatch):
    monkeypatch.chdir(ROOT)
    assert virtualsensors.readme_block(README.read_text()) == virtualsensors.render(Path(VIRTUAL_REPORT))


def test_virtual_sensor_report_covers_the_three_sensor_fault_scenarios():
    import json
    rows = json.loads((ROOT / VIRTUAL_REPORT).read_text())["virtual_sensors"]
    assert {(row["scenario"], row["fault"]) for row in rows if row["period_s"] == 0.01} >= {
        ("yaw-rate-step", "yaw_rate_sensor"), ("steering-angle-step", "steering_angle_sensor"),
        ("yaw-rate-ramp", "yaw_rate_sensor")}
