"""RigClient end to end on sim:// (and socket://), with injected faults.

The invariants under every fault: each command's Future ends in a reply or a clear error; no
request is executed twice; every command answered OK was executed exactly once; after a
reconnection the client's state is what the board reports.
"""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from concurrent.futures import wait

import pytest

from studio.rig.takes import ClientLink, StrobeSettings, TakePlan, TakeRunner

from studio.rig import protocol as P
from studio.rig import sim
from studio.rig.client import (RigClient, RigCommandError, RigDisconnected, RigError, RigState,
                               RigTimeout)
from studio.rig.riglog import read_rig_log

from rig_figures import FIGURES


# Generous waits for (re)connection: with bytes dropped on purpose a handshake can take several
# attempts, and on a loaded 2-core CI machine the 50 ms reply timeouts fire more often. These
# are upper bounds, not sleeps; the invariants below are what the tests check.
READY_S = 20


def make(url, **kw) -> RigClient:
    kw.setdefault("backoff", (0.05, 0.2))
    client = RigClient(url, **kw).start()
    assert client.wait_ready(READY_S), (client.state, client.detail)
    return client


def executed_once(dev: sim.SimDevice) -> Counter:
    counts = Counter(dev.executed)
    dup = {k: v for k, v in counts.items() if v > 1}
    assert not dup, f"requests executed twice: {dup}"
    return counts


def test_connect_command_events_and_log(sim_name, tmp_path):
    states = []
    client = RigClient(f"sim://{sim_name}", log=tmp_path / "session", backoff=(0.05, 0.2))
    client.state_changed.connect(lambda s, d: states.append(s))
    client.start()
    assert client.wait_ready(5)
    assert client.hello.proto == 1 and client.status.wdog == "armed"  # watchdog armed on connect
    r = client.call(P.light([1, 9], True))
    assert r.int("lights") == 0x101 and client.status.lights == 0x101  # model follows replies
    events = []
    client.event_received.connect(events.append)
    client.call(P.strobe_cfg(50, 2000, 0, 3))
    client.call(P.strobe_start())
    deadline = time.monotonic() + 30   # a hang guard only: the 3 flashes take 60 ms of device time
    while not any(e.name == "STROBE OFF" for e in events) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert [e.fields["reason"] for e in events if e.name == "STROBE OFF"] == ["count"]
    assert not client.status.strobe_running  # ... and events
    with pytest.raises(RigCommandError) as err:
        client.call(P.Command("LIGHT 1 SIDEWAYS"))
    assert err.value.code == "ARGS" and "usage: LIGHT" in err.value.message
    client.close()
    assert client.state is RigState.CLOSED and states[:2] == ["connecting", "ready"]
    assert sim.device(sim_name).snapshot()["strobe"] is False
    log = read_rig_log(tmp_path / "session")
    kinds = Counter(r["kind"] for r in log)
    assert kinds["tx"] >= 6 and kinds["rx"] >= 6 and kinds["state"] >= 2
    assert all(isinstance(r["t"], float) and isinstance(r["mono"], float) for r in log)
    tx = [r for r in log if r["kind"] == "tx" and "LIGHT 1,9 ON" in r["line"]]
    rx = [r for r in log if r["kind"] == "rx" and r.get("id") == tx[0]["id"]]
    assert rx and rx[0]["t"] >= tx[0]["t"]  # every command and its reply, timestamped


def test_commands_are_refused_at_once_when_not_connected(sim_name):
    sim.device(sim_name).unplug()
    client = RigClient(f"sim://{sim_name}", backoff=(0.05, 0.1)).start()
    try:
        time.sleep(0.15)
        assert client.state is RigState.ABSENT
        fut = client.submit(P.light(1, True))
        with pytest.raises(RigDisconnected, match="was not sent"):
            fut.result(0.1)
        sim.device(sim_name).plug()
        assert client.wait_ready(3)
    finally:
        client.close()


def test_busy_trigger_commands_wait_for_the_pulse_and_keep_their_order(sim_name):
    client = make(f"sim://{sim_name}")
    a = client.submit(P.rec_start("all"))
    b = client.submit(P.rec_stop("all"))  # the 100 ms pulses of `a` are still running
    c = client.submit(P.light(2, True))
    assert a.result(2).int("rec") == 0xFF
    assert b.result(2).int("rec") == 0 and b.result().int("fired") == 0xFF
    assert c.result(2).ok
    texts = [t for _, t in executed_once(sim.device(sim_name))]
    assert texts.index("REC STOP ALL") < texts.index("LIGHT 2 ON")
    client.close()


def test_latency_longer_than_the_reply_timeout_resends_without_duplicates(sim_name):
    dev = sim.device(sim_name)
    client = make(f"sim://{sim_name}?latency_ms=140", reply_timeout=0.1, attempts=3)
    for i in range(1, 10):
        assert client.call(P.light(i, True)).ok
    assert client.stats["resent"] >= 9 and client.stats["stale_replies"] >= 9
    counts = executed_once(dev)
    assert sum(1 for (_, t) in counts if t.startswith("LIGHT")) == 9
    assert client.read_status().lights == 0x1FF
    client.close()


@pytest.mark.parametrize("drop, garbage", [(0.003, 0.0), (0.0, 0.1), (0.002, 0.05)])
def test_dropped_bytes_and_garbage_lose_nothing_silently(sim_name, drop, garbage):
    dev = sim.device(sim_name)
    client = make(f"sim://{sim_name}?drop={drop}&garbage={garbage}&seed=7",
                  reply_timeout=0.05, attempts=4, heartbeat_s=10)
    outcome = Counter()
    ok_ids = []
    want = 0
    for i in range(150):
        panel, on = i % 9 + 1, (i // 9) % 2 == 0
        if not client.wait_ready(READY_S):
            pytest.fail(f"never reconnected: {client.detail}")
        try:
            r = client.call(P.light(panel, on))
            outcome["ok"] += 1
            ok_ids.append(r.request_id)
        except RigTimeout:
            outcome["timeout"] += 1
        except RigDisconnected:
            outcome["disconnected"] += 1
        want = want | (1 << panel - 1) if on else want & ~(1 << panel - 1)
    counts = executed_once(dev)
    executed_ids = {rid for rid, _ in counts}
    assert all(rid in executed_ids for rid in ok_ids)  # OK means it ran (once)
    assert client.wait_ready(READY_S)
    st = client.read_status()
    assert st.lights == dev.snapshot()["lights"]  # the client reports the board's truth
    FIGURES[f"sim faults drop={drop} garbage={garbage}"] = (
        f"150 commands: {dict(outcome)}; resent {client.stats['resent']}, bad lines "
        f"{client.stats['bad_lines']}, reconnects {client.stats['connects'] - 1}; "
        f"injected {dev.faults.stats}")
    assert outcome["ok"] >= 120
    client.close()


@pytest.mark.parametrize("reset_on_unplug", [True, False])
def test_unplug_mid_take_fails_clearly_and_recovers_with_the_real_state(sim_name, reset_on_unplug):
    dev = sim.device(sim_name, reset_on_unplug=reset_on_unplug)
    client = make(f"sim://{sim_name}", reply_timeout=0.1, attempts=2)
    client.call(P.light("all", True))
    TakeRunner(ClientLink(client)).start(TakePlan("t7", "smile", StrobeSettings(29.97, 2000), lead_s=0.05))
    futures = []
    stop = threading.Event()

    def hammer():
        i = 0
        while not stop.is_set():
            futures.append(client.submit(P.light(i % 9 + 1, i % 2 == 0)))
            i += 1
            time.sleep(0.002)

    def until(what, timeout=30.0):   # a hang guard, not a speed limit: waits for events, not for time
        deadline = time.monotonic() + timeout
        while not what():
            assert time.monotonic() < deadline, "the rig client never got there"
            time.sleep(0.005)

    def failed():
        return [f for f in list(futures) if f.done() and isinstance(f.exception(), RigDisconnected)]

    t = threading.Thread(target=hammer)
    t.start()
    # commands in flight on both sides of the unplug, however loaded the machine: some answered
    # before it, then the rig gone until some of those sent meanwhile have failed
    until(lambda: sum(1 for f in list(futures) if f.done() and f.exception() is None) >= 3)
    dev.unplug()
    until(lambda: client.state in (RigState.FAULT, RigState.CONNECTING))
    until(lambda: len(failed()) >= 1)
    dev.plug()
    assert client.wait_ready(30)
    stop.set()
    t.join()
    wait(futures, timeout=30)
    outcomes = Counter()
    for f in futures:
        exc = f.exception()
        outcomes[type(exc).__name__ if exc else "ok"] += 1
        if exc is not None:
            assert isinstance(exc, RigError) and str(exc)  # a clear error, never silence
    counts = executed_once(dev)
    ok_ids = {f.result().request_id for f in futures if not f.exception()}
    assert ok_ids <= {rid for rid, _ in counts}
    st = client.read_status()
    snap = dev.snapshot()
    assert st.lights == snap["lights"] and st.recording == snap["rec"]
    if reset_on_unplug:  # a USB-powered board rebooted: nothing is recording any more
        assert st.recording == 0 and not st.strobe_running
    else:  # the board kept going: the client re-reads that the take is still on
        assert st.recording == 0xFF and st.strobe_running
    assert outcomes["ok"] > 0 and outcomes["RigDisconnected"] > 0
    FIGURES[f"unplug mid-take (reset_on_unplug={reset_on_unplug})"] = (
        f"{len(futures)} commands in flight around the unplug: {dict(outcomes)}; none executed twice")
    client.close()


def test_heartbeat_feeds_the_watchdog_and_a_silent_host_gets_the_safe_state(sim_name):
    dev = sim.device(sim_name)
    client = make(f"sim://{sim_name}", watchdog_ms=300, heartbeat_s=0.1, safe_lights=[4],
                  safe_on_close=False)
    client.call(P.light("all", True))
    client.call(P.strobe_start())
    time.sleep(0.8)
    snap = dev.snapshot()
    assert snap["wdog"] == "armed" and snap["lights"] == 0x1FF and snap["strobe"]
    client.close()  # the host "dies": no safe command, no more heartbeats
    time.sleep(0.45)
    snap = dev.snapshot()
    assert snap["wdog"] == "tripped" and snap["lights"] == 0b1000 and not snap["strobe"]


def test_close_sends_the_safe_state(sim_name):
    dev = sim.device(sim_name)
    client = make(f"sim://{sim_name}", safe_lights=[1, 2])
    client.call(P.light("all", True))
    TakeRunner(ClientLink(client)).start(TakePlan("t1", strobe=StrobeSettings(29.97, 2000), lead_s=0.05))
    client.close()
    snap = dev.snapshot()
    assert snap["lights"] == 0b11 and not snap["strobe"] and snap["trig"] == 0


def test_the_same_client_over_socket(tmp_path):
    """socket://: the sim firmware behind a TCP port on the loopback interface."""
    fw = sim.SimFirmware()
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    stop = threading.Event()

    def serve():
        conn, _ = srv.accept()
        conn.settimeout(0.02)
        sent = 0
        with conn:
            while not stop.is_set():
                try:
                    data = conn.recv(4096)
                    if not data:
                        break
                    fw.receive(data)
                except socket.timeout:
                    fw.advance()
                while sent < len(fw.out):
                    conn.sendall(fw.out[sent])
                    sent += 1

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    client = make(f"socket://127.0.0.1:{srv.getsockname()[1]}")
    assert client.call(P.light(5, True)).int("lights") == 0b10000
    assert client.ping() < 0.5
    client.close()
    stop.set()
    th.join(2)
    srv.close()
