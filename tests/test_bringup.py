"""``wpconsole bringup`` on can-sim (the real driver and canopen on a virtual bus with emulated drives): it
passes on a healthy arm and writes its report; a reversed drive fails its direction check and stops the jog
before any further joint moves; a reboot in a jog fails naming the node; nothing moves without --jog and a
confirmation; ``serve --require-bringup`` refuses to start without a passing report for the same drives."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from server.cli import main as cli_main
from server.tools.bringup.report import check_required

NODES = [1, 2, 3, 4, 5]


def _run(tmp_path: Path, *extra: str) -> tuple[int, dict[str, Any], str]:
    out = tmp_path / "out"
    code = cli_main(["bringup", "--backend", "can-sim", "--out", str(out), *extra])
    data = json.loads((out / "bringup.json").read_text())
    return code, data, (out / "bringup.md").read_text()


def _check(data: dict[str, Any], node: int, name: str) -> dict[str, Any]:
    return next(c for c in data["checks"] if c["node"] == node and c["name"] == name)


@pytest.fixture(scope="module")
def healthy(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict[str, Any], str, Path]:
    tmp = tmp_path_factory.mktemp("healthy")
    return (*_run(tmp, "--jog", "--yes"), tmp / "out" / "bringup.json")


def test_bringup_passes_on_can_sim_and_writes_the_report(healthy: tuple[int, dict[str, Any], str, Path]) -> None:
    code, data, md, _path = healthy
    assert code == 0
    assert data["passed"] and data["jogged"] == NODES and data["node_ids"] == NODES
    assert [c["status"] for c in data["checks"]].count("fail") == 0
    ident = _check(data, 3, "identity and objects")["values"]
    assert ident["vendor_id"] == "0x0000009A" and ident["device_type"] == "0x00020192"
    assert ident["software_version"].startswith("Whistle") and ident["error_history"] == []
    assert _check(data, 4, "TPDO1 mapping")["values"]["entries"] == ["0x60410010", "0x60640020", "0x60780010"]
    assert _check(data, 5, "mode and SYNC period")["values"]["ip_period"] == "4 x 10^-3 s"
    for n in NODES:
        motion = _check(data, n, "motion")["values"]
        assert motion["commanded_deg"] == pytest.approx(2.0) and abs(motion["ratio"] - 1.0) <= 0.01
        assert _check(data, n, "others still")["values"]["max_dev_deg"] <= 0.05
    shoulder = _check(data, 2, "direction")  # gravity loads the shoulder: its holding current agrees
    assert shoulder["status"] == "pass" and shoulder["values"]["current_a"] < -0.3
    assert _check(data, 1, "direction")["status"] == "skip"  # the base yaw: gravity cannot tell
    assert md.startswith("# Bring-up report: PASSED") and "| jog | 3 | direction | PASS |" in md


def test_reversed_drive_fails_its_direction_check_and_moves_no_further_joint(tmp_path: Path) -> None:
    (
        code,
        data,
        md,
    ) = _run(tmp_path, "--jog", "--yes", "--sim-fault", "direction:3")
    assert code == 1 and not data["passed"]
    failed = [(c["node"], c["name"]) for c in data["checks"] if c["status"] == "fail"]
    assert failed == [(3, "direction")]
    d = _check(data, 3, "direction")["values"]
    assert d["current_a"] > 0.1 and d["gravity_predicted_a"] < -0.1  # pushes against gravity's sign
    assert data["jogged"] == [1, 2]
    assert not any(c["stage"] == "jog" and c["node"] in (4, 5) for c in data["checks"])
    assert _check(data, 3, "others still")["values"]["max_dev_deg"] <= 0.05
    moved = _check(data, 0, "end pose")["values"]["moved_deg"]
    assert max(abs(m) for m in moved) <= 0.01, moved
    assert "| jog | 3 | direction | FAIL |" in md and "stopped at node 3" in md


def test_reboot_in_a_jog_fails_naming_the_node(tmp_path: Path) -> None:
    code, data, _md = _run(tmp_path, "--jog", "--yes", "--sim-fault", "reboot:2")
    assert code == 1
    jog = _check(data, 2, "jog")
    assert jog["status"] == "fail" and "reboot: node 2 (shoulder_pitch)" in jog["message"]
    assert data["jogged"] == [1]
    assert not any(c["stage"] == "jog" and c["node"] in (3, 4, 5) for c in data["checks"])


def test_nothing_moves_without_jog_or_confirmation(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    code, data, _md = _run(tmp_path / "a")
    assert code == 0 and data["passed"] and data["jogged"] == [] and not data["jog_requested"]
    assert not any(c["stage"] == "jog" for c in data["checks"])
    monkeypatch.setattr("builtins.input", lambda prompt: "y")  # anything but "yes" declines
    code, data, _md = _run(tmp_path / "b", "--jog")
    assert code == 1 and data["jogged"] == []
    assert [c["name"] for c in data["checks"] if c["stage"] == "jog"] == ["confirmation"]


@pytest.mark.parametrize(
    "argv",
    [
        ["--backend", "can"],  # no interface/channel
        ["--backend", "can-sim", "--node-ids", "1,2"],
        ["--backend", "can-sim", "--sim-fault", "reboot:9"],
        ["--backend", "can", "--can-interface", "virtual", "--can-channel", "x", "--sim-fault", "direction:1"],
    ],
)
def test_bad_input_exits_2(tmp_path: Path, argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["bringup", *argv, "--out", str(tmp_path)]) == 2
    assert "wpconsole bringup: error:" in capsys.readouterr().err
    assert not (tmp_path / "bringup.json").exists()


@pytest.mark.parametrize("argv", [["--sim-fault", "flip:3"], ["--node-ids", "1,1,2,3,4"], ["--backend", "sim"]])
def test_bad_options_exit_2(tmp_path: Path, argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main(["bringup", "--backend", "can-sim", *argv, "--out", str(tmp_path)])
    assert exc.value.code == 2


def _settings(path: Path | None, backend: str = "can-sim") -> SimpleNamespace:
    return SimpleNamespace(require_bringup=path, backend=backend, arm="workpartner")


def test_require_bringup_accepts_only_a_passing_report_for_the_same_drives(
    healthy: tuple[int, dict[str, Any], str, Path], tmp_path: Path
) -> None:
    _code, data, _md, path = healthy
    check_required(_settings(None))  # not asked for
    check_required(_settings(path))  # passing, same backend, arm and node ids, every joint jogged
    with pytest.raises(ValueError, match="not 'can'"):
        check_required(_settings(path, backend="can"))  # a can-sim report proves nothing about the real drives
    for change, why in (
        ({"passed": False}, "did not pass"),
        ({"node_ids": [1, 2, 3, 4, 6]}, "node ids"),
        ({"jogged": [1, 2]}, "jog covered"),
    ):
        bad = tmp_path / f"{why.replace(' ', '_')}.json"
        bad.write_text(json.dumps(data | change))
        with pytest.raises(ValueError, match=why):
            check_required(_settings(bad))
    with pytest.raises(ValueError, match="cannot read"):
        check_required(_settings(tmp_path / "missing.json"))


def test_serve_refuses_to_start_without_a_passing_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from server.serve import main as serve_main

    missing = tmp_path / "none.json"
    argv = ["--backend", "can-sim", "--port", "0", "--no-viser", "--require-bringup", str(missing)]
    assert serve_main(argv) == 2
    err = capsys.readouterr().err
    assert "--require-bringup" in err and "cannot read" in err


def test_bringup_on_the_can_backend_against_drives_on_a_virtual_channel(tmp_path: Path) -> None:
    """The ``can`` path (open_elmo_arm with interface and channel), here python-can's virtual interface with
    emulated drives on it; its passing report lets ``serve --backend can`` through the bring-up check."""
    from hardware.description import workpartner_description
    from hardware.elmo.cansim import new_channel_name
    from hardware.elmo.emulator import DriveEmulator
    from hardware.sim import SimArm

    desc = workpartner_description()
    chan = new_channel_name()
    emu = DriveEmulator(desc, SimArm(desc, control_period_s=0.004), chan)
    try:
        out = tmp_path / "can"
        argv = ["bringup", "--backend", "can", "--can-interface", "virtual", "--can-channel", chan]
        assert cli_main([*argv, "--jog", "--yes", "--out", str(out)]) == 0
    finally:
        emu.close()
    data = json.loads((out / "bringup.json").read_text())
    assert data["backend"] == "can" and data["channel"] == chan and data["jogged"] == NODES
    check_required(_settings(out / "bringup.json", backend="can"))
