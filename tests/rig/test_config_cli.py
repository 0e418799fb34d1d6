"""Rig configuration (TOML) validation, port discovery, and the `studio rig` CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from studio.cli import main
from studio.rig import sim
from studio.rig.config import RigConfigError, load_config, parse_config
from studio.rig.discovery import SIM_URL, classify, discover


def test_the_built_in_rig_matches_the_firmware_pin_map():
    cfg = load_config()
    assert len(cfg.panels) == 9 and len(cfg.cameras) == 8 and not cfg.warnings
    assert [len(m) for m in cfg.pairs().values()] == [2, 2, 2, 2]
    assert all(sum(c.filtered for c in m) == 1 for m in cfg.pairs().values())
    pins = cfg.expected_pins()
    assert pins == {"strobe": sim.PIN_MAP.split()[0].split("=")[1],
                    "panels": sim.PIN_MAP.split()[1].split("=")[1].split(","),
                    "cameras": sim.PIN_MAP.split()[2].split("=")[1].split(",")}
    assert cfg.presets[cfg.default_preset].command().text == "STROBE CFG 59940 2000 0 0"


def _default_text():
    from studio.rig.config import default_config_path

    return default_config_path().read_text()


@pytest.mark.parametrize("edit, problem", [
    (lambda t: t.replace('pin = "D3"', 'pin = "D2"'), "panels[1].pin: D2 is already used by panels[0]"),
    (lambda t: t.replace('pin = "A0"', 'pin = "D9"'), "D9 is already used by the strobe"),
    (lambda t: t.replace("trigger_width_ms = 100", "trigger_width_ms = 5000", 1),
     "cameras[0].trigger_width_ms: 5000 is invalid: 1..2000 ms"),
    (lambda t: t.replace("freq_hz = 59.94", "freq_hz = 300"), "freq_mhz = 300000 mHz is out of range"),
    (lambda t: t.replace('side = "right"', 'side = "left"', 1), "stereo pair 1 needs one left and one right"),
    (lambda t: t.replace("watchdog_ms = 2000", "watchdog_ms = 5"), "rig.watchdog_ms: 5 is invalid"),
    (lambda t: t.replace('[rig]', '[rig]\nbrightness = 3'), "rig.brightness: unknown key"),
    (lambda t: t.replace('default = "ntsc-60i"', 'default = "imax"'), "strobe.default: 'imax' is not"),
    (lambda t: t.replace('pin = "D13"', 'pin = "D0"'), "panels[8].pin: 'D0' is invalid"),
    (lambda t: t + "\n[[panels]]\nnumber = 9\npin = \"A5\"\n", "panels: number 9 is used twice"),
    (lambda t: t.replace("[rig]", "[rig"), "not valid TOML"),
])
def test_invalid_configs_name_every_problem(edit, problem):
    with pytest.raises(RigConfigError) as err:
        parse_config(edit(_default_text()), "stage.toml")
    assert any(problem in p for p in err.value.problems), err.value.problems
    assert "stage.toml" in str(err.value)


def test_soft_issue_is_a_warning():
    cfg = parse_config(_default_text().replace("filtered = true", "filtered = false", 1))
    assert cfg.warnings == ["stereo pair 1: expected exactly one camera behind the colour filter, found 0"]


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(RigConfigError, match="cannot read the file"):
        load_config(tmp_path / "nope.toml")


def test_discovery_classifies_usb_ids_and_offers_the_emulators():
    assert classify(0x2341) == "arduino" and classify(0x1A86) == "usb-serial"
    assert classify(None) == "serial"
    cands = discover()
    assert cands[-1].url == SIM_URL and cands[-1].kind == "sim"


# -- the emulator's pty link lives in a private per-user folder (issue 14 §4) ------------------
@pytest.fixture
def shared_tmp(tmp_path, monkeypatch):
    """A stand-in for the shared /tmp, with no XDG_RUNTIME_DIR (as under cron or ssh without systemd)."""
    import tempfile

    monkeypatch.delenv("XDG_RUNTIME_DIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


def test_the_pty_link_fallback_is_a_private_folder_made_0700(shared_tmp):
    import os
    import stat

    from studio.rig.discovery import emulator_link_path

    link = emulator_link_path()
    folder = link.parent
    assert folder.parent == shared_tmp and str(os.getuid()) in folder.name
    st = os.lstat(folder)
    assert stat.S_ISDIR(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.getuid()
    assert emulator_link_path() == link  # stable: `studio rig ports` finds what `emulate` made


def test_a_private_xdg_runtime_dir_is_used_and_a_shared_one_is_not(shared_tmp, monkeypatch):
    import os

    from studio.rig.discovery import emulator_link_path

    xdg = shared_tmp / "run-user"
    xdg.mkdir(mode=0o700)
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(xdg))
    assert emulator_link_path().parent == xdg
    os.chmod(xdg, 0o1777)  # world-writable: not private, so the fallback is used
    assert emulator_link_path().parent.parent == shared_tmp


@pytest.mark.parametrize("plant", ["open folder", "symlink"])
def test_a_planted_runtime_folder_is_refused_naming_it(shared_tmp, plant, capsys):
    import os

    from studio.rig.discovery import RuntimeDirError, emulator_link_path, runtime_dir

    path = runtime_dir(create=False)
    if plant == "open folder":
        path.mkdir(mode=0o777)
        os.chmod(path, 0o777)
    else:
        elsewhere = shared_tmp / "attacker"
        elsewhere.mkdir(mode=0o700)
        path.symlink_to(elsewhere)
    with pytest.raises(RuntimeDirError, match=str(path)):
        emulator_link_path()
    # the CLI says so in one line, before starting anything
    code = main(["rig", "emulate", "--for", "1"])
    assert code == 2 and str(path) in capsys.readouterr().err


def test_discovery_ignores_a_link_in_a_folder_that_is_not_private(shared_tmp):
    import os

    from studio.rig.discovery import runtime_dir

    path = runtime_dir(create=False)
    path.mkdir(mode=0o700)
    (path / "studio-rig-emulator-pty").symlink_to("/dev/null")
    assert any(c.kind == "emulator" for c in discover())
    os.chmod(path, 0o755)
    assert not any(c.kind == "emulator" for c in discover())


# -- CLI --------------------------------------------------------------------------------------
def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_drives_the_sim(capsys, sim_name, tmp_path):
    url = f"sim://{sim_name}?reset_on_unplug=0"
    code, out, _ = run_cli(capsys, "rig", "--port", url, "lights", "on", "1,3")
    assert code == 0 and json.loads(out) == {"lights": [1, 3]}
    code, out, _ = run_cli(capsys, "rig", "--port", url, "--log", str(tmp_path), "take", "start",
                           "--name", "t1", "--expression", "smile")
    take = json.loads(out)
    assert code == 0 and take["record"]["rec"] == "0xFF" and take["strobe"]["freq_hz"] > 0   # the one take-record format
    code, out, _ = run_cli(capsys, "rig", "--port", url, "status")
    st = json.loads(out)
    assert st["lights"] == [1, 3] and st["strobe"]["running"] and st["recording"] == list(range(1, 9))
    assert st["watchdog"]["state"] == "off"  # one-shot CLI calls leave the watchdog alone
    code, out, _ = run_cli(capsys, "rig", "--port", url, "ping", "--count", "3")
    assert json.loads(out)["count"] == 3
    assert (tmp_path / "rig-log.jsonl").exists()


def test_cli_strobe_presets_and_errors(capsys, sim_name):
    url = f"sim://{sim_name}"
    code, out, _ = run_cli(capsys, "rig", "--port", url, "strobe", "set", "--preset", "film-24")
    assert code == 0 and json.loads(out)["configured"]["period_ns"] == 41668000
    code, out, err = run_cli(capsys, "rig", "--port", url, "strobe", "set", "--width", "99999")
    assert code == 2 and "width_us = 99999 µs is out of range" in err
    code, _, err = run_cli(capsys, "rig", "--port", url, "lights", "on", "12")
    assert code == 2 and "numbers must be 1..9" in err
    code, _, err = run_cli(capsys, "rig", "--port", url, "strobe", "start", "--preset", "nope")
    assert code == 2 and "no strobe preset 'nope'" in err
    code, _, err = run_cli(capsys, "rig", "--port", "/dev/ttyNOPE", "status")
    assert code == 2 and "cannot reach the rig at /dev/ttyNOPE" in err


def test_cli_emulate_starts_the_real_firmware(firmware_build, tmp_path, monkeypatch):
    """`studio rig emulate` prints the port; `studio rig --port <it> hello` talks to it."""
    env = {"STUDIO_CACHE_DIR": str(firmware_build.elf.parent.parent.parent), "PYTHONPATH": ":".join(sys.path)}
    link = tmp_path / "rig-pty"
    import os

    proc = subprocess.Popen([sys.executable, "-m", "studio", "rig", "emulate", "--link", str(link),
                             "--for", "20"], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, **env})
    try:
        lines = []
        while True:
            line = proc.stdout.readline()
            assert line, "emulate exited early"
            lines.append(line)
            if line.startswith("}"):
                break
        info = json.loads("".join(lines))
        assert info["port"].startswith("/dev/pts/") and info["link"] == str(link)
        out = subprocess.run([sys.executable, "-m", "studio", "rig", "--port", str(link), "hello"],
                             capture_output=True, text=True, env={**os.environ, **env}, timeout=20)
        assert out.returncode == 0, out.stderr
        hello = json.loads(out.stdout)
        assert hello["firmware"] == "1.0.0" and hello["pins"]["strobe"] == "D9" and not hello["warnings"]
    finally:
        proc.terminate()
        proc.wait(10)
