"""The wire protocol without any port: framing, parsing, builders and their validation."""

import pytest

from studio.rig import protocol as P


def test_crc8_matches_the_standard_check_value():
    # CRC-8 (poly 0x07, init 0, no reflection): the catalogue's check value for "123456789"
    assert P.crc8(b"123456789") == 0xF4
    assert P.crc8(b"") == 0


def test_request_encoding_carries_id_and_checksum():
    line = P.light([1, 3], True).encode(42)
    assert line.startswith(b"42 LIGHT 1,3 ON*") and line.endswith(b"\n")
    body, hh = line[:-1].split(b"*")
    assert int(hh, 16) == P.crc8(body)
    with pytest.raises(ValueError, match="1..65535"):
        P.ping().encode(0)


@pytest.mark.parametrize("sel, text", [
    ("all", "ALL"), ([3, 1, 3], "1,3"), (5, "5"), ("2,4", "2,4"), (range(1, 10), "ALL"),
])
def test_selections(sel, text):
    assert P.format_selection(sel, 9) == text


@pytest.mark.parametrize("sel", [[0], [10], "1,x", [], None])
def test_bad_selections_are_refused_before_sending(sel):
    with pytest.raises(ValueError):
        P.light(sel, True)


def test_safe_lights_accepts_none():
    assert P.safe_lights(None).text == "SAFE LIGHTS NONE"
    assert P.safe_lights([9]).text == "SAFE LIGHTS 9"


def test_parse_reply_event_and_error():
    ok = P.parse_line(P.frame("7 OK lights=0x1FF"))
    assert isinstance(ok, P.Reply) and ok.ok and ok.request_id == 7 and ok.int("lights") == 0x1FF
    err = P.parse_line(P.frame("8 ERR RANGE width_us must be 10..8333 (half the period)"))
    assert not err.ok and err.code == "RANGE" and err.message.startswith("width_us must be")
    untrusted = P.parse_line(P.frame("- ERR CRC checksum mismatch"))
    assert untrusted.request_id is None and untrusted.code == "CRC"
    ev = P.parse_line(P.frame("! STROBE ON t=123 period_ns=16683500 width_ns=2000000"))
    assert isinstance(ev, P.Event) and ev.name == "STROBE ON" and ev.t_us == 123
    assert ev.fields["period_ns"] == "16683500"


@pytest.mark.parametrize("raw", [
    b"7 OK lights=0x1FF",  # no checksum
    b"7 OK lights=0x1FF*00",  # wrong checksum
    b"\xff\xfe*12",  # not ASCII
    P.frame("7 MAYBE")[:-1],  # neither OK nor ERR
    P.frame("x OK")[:-1],  # id not a number
    P.frame("! t=1")[:-1],  # event without a name
    P.frame("7 OK lights")[:-1],  # field without '='
])
def test_malformed_lines_raise_protocol_error(raw):
    with pytest.raises(P.ProtocolError):
        P.parse_line(raw)


@pytest.mark.parametrize("freq_mhz, period_ns, tick", [
    (60000, 16666500, 500),  # /8: 0.5 µs ticks
    (59940, 16683500, 500),
    (24000, 41668000, 4000),  # /64: one period does not fit 16 bits at /8
    (1000, 1000000000, 16000),  # /256
    (200000, 5000000, 500),
])
def test_strobe_plan_matches_the_timer(freq_mhz, period_ns, tick):
    plan = P.plan_strobe(freq_mhz, 1000, 0)
    assert plan.period_ns == period_ns and plan.tick_ns == tick
    assert abs(plan.frequency_hz - freq_mhz / 1000) / (freq_mhz / 1000) < 1e-3
    assert abs(plan.width_ns - 1_000_000) <= tick / 2  # rounded to the nearest tick
    assert plan.phase_ns == 2 * tick  # phase is at least 2 ticks


@pytest.mark.parametrize("args, match", [
    ((0.5, 1000), "freq_mhz = 500 mHz is out of range 1000..200000"),
    ((250, 1000), "out of range"),
    ((60, 9000), "width_us = 9000 µs is out of range 10..8333"),
    ((60, 5), "width_us = 5"),
    ((60, 1000, 17000), "phase_us = 17000 µs is out of range 0..16665"),
    ((60, 1000, 0, -1), "count = -1 pulses is out of range"),
    (("fast", 1000), "must be a number of Hz"),
])
def test_strobe_cfg_validation_names_units_and_ranges(args, match):
    with pytest.raises(ValueError, match=match):
        P.strobe_cfg(*args)


def test_other_builders_validate():
    assert P.strobe_cfg(59.94, 2000).text == "STROBE CFG 59940 2000 0 0"
    assert P.trig_shape("all", 100, False).text == "TRIG SHAPE ALL 100 LOW"
    with pytest.raises(ValueError, match="1..2000 ms"):
        P.trig_shape(1, 0)
    assert P.wdog(0).text == "WDOG 0"
    with pytest.raises(ValueError, match="100..60000 ms"):
        P.wdog(50)
    assert not P.status().mutating and P.rec_start().mutating


def test_status_and_hello_views():
    st = P.RigStatus.from_reply(P.parse_line(P.frame(
        "3 OK lights=0x005 strobe=1 pulses=12 freq_mhz=59940 width_us=2000 phase_us=0 count=0 "
        "rec=0x81 trig=0x00 wdog_ms=2000 wdog=armed safe=0x000 t=99")))
    assert st.light_on(1) and not st.light_on(2) and st.light_on(3)
    assert st.camera_recording(1) and st.camera_recording(8) and not st.camera_recording(2)
    assert st.to_dict()["recording"] == [1, 8] and st.freq_hz == pytest.approx(59.94)
    with pytest.raises(P.ProtocolError, match="incomplete STATUS"):
        P.RigStatus.from_reply(P.parse_line(P.frame("3 OK lights=0x005")))
    h = P.Hello.from_reply(P.parse_line(P.frame(
        "1 OK proto=1 fw=1.0.0 board=uno mcu=atmega328p f_cpu=16000000 panels=9 cameras=8 "
        "strobe=D9 panel_pins=D2,D3 cam_pins=A0,A1")))
    assert h.proto == 1 and h.panel_pins == ("D2", "D3") and h.strobe_pin == "D9"
