"""The sim:// emulator: command/response pairs on a controlled clock, and its fault injection."""

import pytest
import serial

import studio.rig  # noqa: F401  (registers sim://)
from studio.rig import protocol as P
from studio.rig import sim


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def exchange(fw, text, crc=True):
    """Send one line; return the parsed lines it produced (replies and events)."""
    before = len(fw.out)
    fw.receive((P.frame(text) if crc else text.encode() + b"\n"), fw.clock())
    return [P.parse_line(x) for x in fw.out[before:]]


def reply_of(lines):
    (r,) = [x for x in lines if isinstance(x, P.Reply)]
    return r


@pytest.fixture
def fw():
    return sim.SimFirmware(Clock())


def test_boot_event_and_handshake(fw):
    assert P.parse_line(fw.out[0]).name == "BOOT"
    h = P.Hello.from_reply(reply_of(exchange(fw, "1 HELLO")))
    assert h.proto == P.PROTOCOL_VERSION and h.panels == 9 and h.cameras == 8
    assert h.strobe_pin == "D9" and len(h.panel_pins) == 9 and len(h.camera_pins) == 8


@pytest.mark.parametrize("line, code", [
    ("PING", "ID"), ("0 PING", "ID"), ("70000 PING", "ID"), ("5", "ARGS"),
    ("5 FLY", "UNKNOWN"), ("5 LIGHT 10 ON", "RANGE"), ("5 LIGHT 1,,2 ON", "RANGE"),
    ("5 LIGHT one ON", "ARGS"), ("5 LIGHT 1 DIM", "ARGS"), ("5 LIGHT 1", "ARGS"),
    ("5 STROBE CFG 60000 9000 0 0", "RANGE"), ("5 STROBE CFG 99999999999 1 0 0", "ARGS"),
    ("5 STROBE CFG 500 1000 0 0", "RANGE"), ("5 STROBE CFG 60000 1000 0 2000000", "RANGE"),
    ("5 REC START 9", "RANGE"), ("5 TRIG SHAPE 1 0 HIGH", "RANGE"),
    ("5 TRIG SHAPE 1 10 SIDEWAYS", "ARGS"), ("5 WDOG 50", "RANGE"), ("5 SAFE", "ARGS"),
    ("5 A B C D E F G H I", "ARGS"),
])
def test_invalid_requests_get_err_with_code(fw, line, code):
    r = reply_of(exchange(fw, line))
    assert not r.ok and r.code == code, r.raw
    assert r.message  # every error explains itself


def test_integrity_errors_reply_with_untrusted_id(fw):
    r = reply_of(exchange(fw, "9 PING*00", crc=False))
    assert r.request_id is None and r.code == "CRC"
    fw.receive(b"9 PING" + b"x" * 80 + b"\n")
    assert P.parse_line(fw.out[-1]).code == "TOOLONG"
    fw.receive(b"9 P\x01NG\n")
    assert P.parse_line(fw.out[-1]).code == "CHAR"
    assert reply_of(exchange(fw, "10 PING", crc=False)).ok  # the checksum is optional


def test_a_resent_request_is_answered_again_but_not_executed_again(fw):
    first = reply_of(exchange(fw, "20 REC START ALL"))
    fw.clock.t += 0.5  # the pulses are over
    again = reply_of(exchange(fw, "20 REC START ALL"))
    assert again.raw == first.raw  # byte for byte the cached reply
    assert [i for i, _ in fw.executed].count(20) == 1
    other = reply_of(exchange(fw, "20 REC STOP ALL"))  # same id, other content: new request
    assert other.ok and other.int("rec") == 0


def test_record_pulses_only_the_cameras_that_change_and_busy_while_pulsing(fw):
    r = reply_of(exchange(fw, "1 REC START 1,3"))
    assert r.int("rec") == 0b101 and r.int("fired") == 0b101
    assert reply_of(exchange(fw, "2 REC STOP 1")).code == "BUSY"  # pulse of camera 1 running
    fw.clock.t += 0.101
    r = reply_of(exchange(fw, "3 REC START ALL"))
    assert r.int("fired") == 0xFF & ~0b101 and r.int("rec") == 0xFF
    fw.clock.t += 0.2
    r = reply_of(exchange(fw, "4 REC START ALL"))
    assert r.int("fired") == 0  # idempotent: nobody is pulsed twice


def test_counted_strobe_ends_by_itself(fw):
    assert reply_of(exchange(fw, "1 STROBE CFG 50000 2000 0 5")).ok
    lines = exchange(fw, "2 STROBE START")
    assert any(isinstance(x, P.Event) and x.name == "STROBE ON" for x in lines)
    assert reply_of(exchange(fw, "3 STROBE CFG 60000 1000 0 0")).code == "BUSY"
    fw.clock.t += 0.5
    fw.advance()
    ev = P.parse_line(fw.out[-1])
    assert ev.name == "STROBE OFF" and ev.fields["reason"] == "count" and ev.fields["pulses"] == "5"


def test_host_watchdog_goes_safe(fw):
    exchange(fw, "1 SAFE LIGHTS 5")
    exchange(fw, "2 LIGHT ALL ON")
    exchange(fw, "3 STROBE START")
    exchange(fw, "4 WDOG 300")
    fw.clock.t += 0.2
    exchange(fw, "5 PING")  # a heartbeat in time
    fw.clock.t += 0.25
    fw.advance()
    assert fw.wdog_state == "armed"
    fw.clock.t += 0.1
    fw.advance()
    names = [P.parse_line(x).name for x in fw.out[-3:]]
    assert names == ["WDOG", "STROBE OFF", "SAFE"]
    assert fw.lights == 0b10000 and not fw.strobe.running and fw.pulsing == 0
    st = P.RigStatus.from_reply(reply_of(exchange(fw, "6 STATUS")))
    assert st.wdog == "armed"  # any request re-arms it


def test_reset_restores_defaults_but_keeps_the_record_belief(fw):
    exchange(fw, "1 LIGHT ALL ON")
    exchange(fw, "2 REC START 2")
    exchange(fw, "3 TRIG SHAPE ALL 50 LOW")
    r = reply_of(exchange(fw, "4 RESET"))
    assert r.int("rec") == 0b10
    st = P.RigStatus.from_reply(reply_of(exchange(fw, "5 STATUS")))
    assert st.lights == 0 and st.freq_mhz == 60000
    assert reply_of(exchange(fw, "6 TRIG GET")).fields["low"] == "0x00"


# -- the port --------------------------------------------------------------------------------
def test_sim_port_round_trip_and_unplug(sim_name):
    port = serial.serial_for_url(f"sim://{sim_name}", timeout=0.5)
    port.write(P.ping().encode(1))
    line = port.readline()
    while line.startswith(b"!"):
        line = port.readline()
    assert P.parse_line(line).ok
    sim.device(sim_name).unplug()
    with pytest.raises(serial.SerialException, match="unplugged"):
        port.write(P.ping().encode(2))
    with pytest.raises(serial.SerialException, match="unplugged"):
        serial.serial_for_url(f"sim://{sim_name}")
    sim.device(sim_name).plug()
    port2 = serial.serial_for_url(f"sim://{sim_name}", timeout=0.5)
    assert P.parse_line(port2.readline()).name == "BOOT"  # USB-powered: a fresh boot
    with pytest.raises(serial.SerialException):  # the old handle stays dead
        port.read(1)


def test_sim_faults_from_the_url(sim_name):
    port = serial.serial_for_url(f"sim://{sim_name}?latency_ms=30&drop=0.5&seed=3", timeout=0.01)
    dev = sim.device(sim_name)
    assert dev.faults.latency_s == pytest.approx(0.03) and dev.faults.drop == 0.5
    port.reset_input_buffer()
    for i in range(1, 41):
        port.write(P.ping().encode(i))
    assert dev.faults.stats["dropped"] > 0
    with pytest.raises(ValueError, match="unknown sim:// option"):
        serial.serial_for_url(f"sim://{sim_name}?lag=3")


def test_changes_need_a_checksum_queries_do_not(fw):
    r = reply_of(exchange(fw, "11 LIGHT 1 ON", crc=False))
    assert r.request_id is None and r.code == "CRC" and "required" in r.message
    assert fw.lights == 0 and not fw.executed  # refused, not executed
    assert reply_of(exchange(fw, "12 STATUS", crc=False)).ok
    assert reply_of(exchange(fw, "13 TRIG GET", crc=False)).ok
