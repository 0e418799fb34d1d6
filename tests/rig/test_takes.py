"""The one take sequence (studio.rig.takes) on sim://: order, lead-in and tail on the device clock,
one record format, busy, a failure that leaves the rig dark, and the CLI over the same runner."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from studio.rig import protocol as P
from studio.rig import sim
from studio.rig.client import RigClient
from studio.rig.riglog import read_rig_log
from studio.rig.takes import ClientLink, StrobeSettings, TakeError, TakePlan, TakeRunner, TakeState


S = StrobeSettings(29.97, 2000)


def _client(url, tmp_path):
    c = RigClient(url, log=tmp_path, reply_timeout=0.2).start()
    assert c.wait_ready(8), c.detail
    return c


def test_take_sequence_starts_and_ends_dark(sim_name, tmp_path):
    client = _client(f"sim://{sim_name}", tmp_path)
    runner = TakeRunner(ClientLink(client))
    states = []
    runner.state_changed.connect(states.append)
    start = runner.start(TakePlan("t001", "smile", StrobeSettings(29.97, 2000), lead_s=0.3, tail_s=0.15))
    assert runner.state is TakeState.RECORDING and runner.busy
    with pytest.raises(TakeError, match="stop it"):
        runner.start(TakePlan("t002", strobe=S))
    time.sleep(0.2)
    stop = runner.stop()
    client.close()
    assert states == ["starting", "recording", "stopping", "idle"]
    log = read_rig_log(tmp_path)
    sent = [r["line"].split(" ", 1)[1].split("*")[0] for r in log if r["kind"] == "tx" and not r["internal"]]
    verbs = [" ".join(s.split()[:2]) for s in sent]
    marks = ["STROBE CFG", "STROBE START", "STROBE START", "STROBE CFG"]     # two single-flash sync marks
    assert verbs == ["STROBE CFG", "REC START", *marks, "STROBE START", "STROBE STOP", *marks, "REC STOP"]
    assert [s for s in sent if s.startswith("STROBE CFG")][1].endswith(" 1")   # a mark is one flash
    # device µs: dark for ≥ lead after the triggers, ≥ tail before they stop; marks 2.5 periods apart
    ons = [r["t_dev_us"] for r in log if r["kind"] == "rx" and r.get("name") == "STROBE ON"]
    offs = [r["t_dev_us"] for r in log if r["kind"] == "rx" and r.get("name") == "STROBE OFF"]
    assert len(ons) == 5 and ons[0] - int(start.record["t"]) >= 0.3e6
    # the host times the marks (sleep_until on the link clock): never early, later on a loaded
    # machine — the sync reads each mark's device time from the log, so later costs nothing
    assert ons[1] - ons[0] >= 2.5e6 / 29.97 - 5e3
    assert int(stop.record["t"]) - offs[-1] >= 0.15e6
    takes = [r for r in log if r["kind"] == "take"]
    assert [t["action"] for t in takes] == ["start", "stop"]
    assert set(takes[0]) >= {"name", "expression", "lead_s", "tail_s", "marks", "strobe", "record"}
    assert takes[0]["strobe"] == {"freq_hz": 29.97, "width_us": 2000, "phase_us": 0}
    assert takes[0]["name"] == "t001" and takes[0]["tail_s"] == 0.15 and "pulses" in takes[1]["strobe"]


def test_an_unplug_during_the_lead_in_fails_the_take_clearly(sim_name, tmp_path):
    client = _client(f"sim://{sim_name}", tmp_path)
    client.backoff = (0.1, 0.2)
    runner = TakeRunner(ClientLink(client))
    failures = []
    runner.take_failed.connect(failures.append)
    runner.start_async(TakePlan("yanked", strobe=S, lead_s=0.5))
    time.sleep(0.2)
    dev = sim.device(sim_name)
    dev.unplug()
    deadline = time.monotonic() + 10
    while runner.state is not TakeState.FAILED and time.monotonic() < deadline:
        time.sleep(0.02)
    assert runner.state is TakeState.FAILED and not runner.busy
    assert failures and "start of take yanked failed" in failures[0]
    dev.plug()
    assert client.wait_ready(8)
    snap = dev.snapshot()
    assert not snap["strobe"]                               # the strobe never started
    runner.start(TakePlan("again", strobe=S, lead_s=0.05))           # the next take is allowed
    runner.stop()
    client.close()
    assert any(r["kind"] == "note" and "yanked" in r.get("message", "") for r in read_rig_log(tmp_path))


def test_async_start_and_stop_for_the_gui(sim_name, tmp_path):
    client = _client(f"sim://{sim_name}", tmp_path)
    runner = TakeRunner(ClientLink(client))
    started, stopped = [], []
    runner.take_started.connect(started.append)
    runner.take_stopped.connect(stopped.append)
    runner.start_async(TakePlan("t9", strobe=S, lead_s=2.0))
    time.sleep(0.1)
    runner.stop_async().join(10)       # a stop during the lead-in: the start ends early, then stops
    assert started and stopped and runner.state is TakeState.IDLE
    client.close()


def test_cli_take_start_and_stop_use_the_runner(run_firmware, tmp_path):
    emu = run_firmware(speed=1.0)
    base = [sys.executable, "-m", "studio", "rig", "--port", emu.port, "--log", str(tmp_path)]
    out = subprocess.run(base + ["take", "start", "--name", "t5", "--lead", "0.2"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["lead_s"] == 0.2
    out = subprocess.run(base + ["take", "stop", "--name", "t5"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    takes = [r for r in read_rig_log(tmp_path) if r["kind"] == "take"]
    assert [(t["action"], t["name"]) for t in takes] == [("start", "t5"), ("stop", "t5")]
    assert takes[0]["strobe"]["freq_hz"] == 59.94 and takes[0]["marks"] == 2


def test_broken_pipe_and_sim_state_are_said(sim_name):
    out = subprocess.run(f"{sys.executable} -m studio rig --port sim://x lights on | head -c 1",
                         shell=True, capture_output=True, text=True)
    assert "Traceback" not in out.stderr and "BrokenPipe" not in out.stderr
    assert "gone when the command ends" in out.stderr
