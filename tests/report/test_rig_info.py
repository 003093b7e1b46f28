"""The rig and the devices' identities in words (issue 26), as the export's configuration and
the progress report's session lines show them."""

from __future__ import annotations

from fesapp.report.build import _config_summary
from fesapp.report.rig_info import rig_lines

RIG = {
    "kind": "hardware",
    "device": "p24",
    "stimulator": "/dev/ttyUSB0",
    "can": "socketcan:can0",
    "saved_rig": {
        "name": "ward",
        "file": "/etc/xdg/fesapp/rigs.toml",
        "settings": {"stimulator": "/dev/ttyUSB0", "device": "p24", "node_id": 2},
    },
    "devices": {
        "stimulator": {
            "kind": "RehaStim P24 / RehaMove3", "protocol": "ScienceMode4 mid level",
            "protocol_version": "4.0.5", "device_id": "RM3-7", "firmware": "3.2.1",
        },
        "encoder": {"kind": "CiA 406 encoder", "node_id": 2, "units_per_rev": 4096},
    },
}  # fmt: skip


def test_rig_and_devices_in_words() -> None:
    assert rig_lines({"rig": RIG}) == [
        (
            "Rig",
            "saved rig ward (/etc/xdg/fesapp/rigs.toml: stimulator /dev/ttyUSB0, device p24, "
            "node_id 2); hardware, stimulator /dev/ttyUSB0, encoder on socketcan:can0",
        ),
        ("Stimulator", "P24 device id RM3-7, firmware 3.2.1, ScienceMode 4.0.5"),
        ("Encoder", "CiA 406 encoder node 2, 4096 counts per revolution"),
    ]
    rehastim2 = {"kind": "RehaStim2", "protocol": "ScienceMode2", "protocol_version": 1}
    lines = rig_lines({"rig": {"kind": "bench", "devices": {"stimulator": rehastim2}}})
    assert lines[1] == ("Stimulator", "RehaStim2, ScienceMode2 protocol version 1")


def test_a_session_recorded_before_says_what_is_missing() -> None:
    assert rig_lines({}) == []
    assert rig_lines({"rig": {"kind": "mock", "stimulator": "mock-rehastim2://x"}})[1] == (
        "Stimulator",
        "identity not recorded",
    )


def test_the_export_configuration_has_the_rig_rows() -> None:
    rows = dict(_config_summary({"rig": RIG}, 3))
    assert rows["stimulator identity"] == "P24 device id RM3-7, firmware 3.2.1, ScienceMode 4.0.5"
    assert rows["rig in use"].startswith("saved rig ward")
    assert rows["encoder identity"].startswith("CiA 406 encoder node 2")
