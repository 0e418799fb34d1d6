"""The rig configuration (TOML): cameras, panels, pins, strobe presets, safe state.

Example (``resources/rig/default.toml`` is the studio's built-in rig)::

    [rig]
    name = "Capture stage A"
    port = "sim://stage-a"          # optional default port URL
    watchdog_ms = 2000              # host silence before the firmware goes safe (0 = off)
    safe_lights = "none"            # panels lit in the safe state: "all", "none" or [1, 5]

    [[panels]]
    number = 1                      # 1..9, as the firmware numbers them
    name = "key left"
    pin = "D2"                      # must match the firmware's pin map (checked on connect)

    [[cameras]]
    number = 1                      # 1..8
    name = "pair 1 left"
    pair = 1                        # stereo pair 1..4
    side = "left"                   # left | right
    filtered = false                # behind the colour filter (one per pair)
    pin = "A0"
    trigger_width_ms = 100          # record-button pulse, 1..2000 ms
    trigger_polarity = "high"       # high | low (active level)

    [strobe]
    default = "ntsc-60"
    [strobe.presets.ntsc-60]
    freq_hz = 59.94                 # 1..200 Hz
    width_us = 2000                 # 10 µs .. half the period
    phase_us = 0
    count = 0                       # 0 = until stopped

:func:`load_config` raises :class:`RigConfigError` listing every problem with its location
(``cameras[3].pair: ...``); soft issues (a pair without exactly one filtered camera) go to
``RigConfig.warnings``.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from studio.rig import protocol as P

UNO_PINS = {f"D{i}" for i in range(2, 14)} | {f"A{i}" for i in range(6)}  # D0/D1 are the UART


class RigConfigError(ValueError):
    """An invalid rig configuration; ``problems`` lists each one with its location."""

    def __init__(self, source: str, problems: list[str]):
        super().__init__(f"invalid rig configuration {source}:\n  - " + "\n  - ".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class Panel:
    number: int
    name: str
    pin: str


@dataclass(frozen=True)
class Camera:
    number: int
    name: str
    pair: int
    side: str
    filtered: bool
    pin: str
    trigger_width_ms: int = 100
    trigger_active_high: bool = True


@dataclass(frozen=True)
class StrobePreset:
    name: str
    freq_hz: float
    width_us: int
    phase_us: int = 0
    count: int = 0

    def command(self) -> P.Command:
        return P.strobe_cfg(self.freq_hz, self.width_us, self.phase_us, self.count)


@dataclass
class RigConfig:
    name: str
    panels: list[Panel]
    cameras: list[Camera]
    presets: dict[str, StrobePreset]
    default_preset: str
    port: str | None = None
    watchdog_ms: int = 2000
    safe_lights: list[int] = field(default_factory=list)
    strobe_pin: str = "D9"
    warnings: list[str] = field(default_factory=list)
    source: str = "<built-in>"

    def pairs(self) -> dict[int, list[Camera]]:
        """Cameras by stereo pair, left before right."""
        out: dict[int, list[Camera]] = {}
        for cam in sorted(self.cameras, key=lambda c: (c.pair, c.side != "left")):
            out.setdefault(cam.pair, []).append(cam)
        return dict(sorted(out.items()))

    def camera(self, number: int) -> Camera:
        return next(c for c in self.cameras if c.number == number)

    def panel(self, number: int) -> Panel:
        return next(p for p in self.panels if p.number == number)

    def expected_pins(self) -> dict:
        """For :class:`~studio.rig.client.RigClient` ``expected_pins``: checked on connect."""
        return {"strobe": self.strobe_pin,
                "panels": [p.pin for p in sorted(self.panels, key=lambda p: p.number)],
                "cameras": [c.pin for c in sorted(self.cameras, key=lambda c: c.number)]}

    def trigger_commands(self) -> list[P.Command]:
        """TRIG SHAPE commands that apply the configured pulse shapes."""
        return [P.trig_shape(c.number, c.trigger_width_ms, c.trigger_active_high)
                for c in sorted(self.cameras, key=lambda c: c.number)]


def default_config_path() -> Path:
    from studio.resources import resource_path

    return resource_path("rig", "default.toml")


def load_config(path: str | Path | None = None) -> RigConfig:
    """Read and validate a rig configuration (``None``: the built-in default)."""
    p = Path(path) if path is not None else default_config_path()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise RigConfigError(str(p), [f"cannot read the file: {exc.strerror or exc}"]) from None
    return parse_config(text, str(p))


def parse_config(text: str, source: str = "<string>") -> RigConfig:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigConfigError(source, [f"not valid TOML: {exc}"]) from None
    problems: list[str] = []
    warnings: list[str] = []
    cfg = _build(data, problems, warnings)
    if problems:
        raise RigConfigError(source, problems)
    assert cfg is not None
    cfg.warnings = warnings
    cfg.source = source
    return cfg


def _unknown(where: str, table: dict, allowed: set[str], problems: list[str]) -> None:
    for key in table:
        if key not in allowed:
            problems.append(f"{where}.{key}: unknown key (allowed: {', '.join(sorted(allowed))})")


def _get(where: str, table: dict, key: str, kind: type | tuple, problems: list[str],
         default: Any = ..., check=None, hint: str = "") -> Any:
    if key not in table:
        if default is ...:
            problems.append(f"{where}.{key}: missing")
        return None if default is ... else default
    value = table[key]
    if isinstance(value, bool) and kind in (int, float, (int, float)):
        problems.append(f"{where}.{key}: expected a number, got {value!r}")
        return None
    if not isinstance(value, kind):
        name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        problems.append(f"{where}.{key}: expected {name}, got {value!r}")
        return None
    if check is not None and not check(value):
        problems.append(f"{where}.{key}: {value!r} is invalid{': ' + hint if hint else ''}")
        return None
    return value


def _numbers(where: str, value: Any, n: int, problems: list[str]) -> list[int]:
    if isinstance(value, str) and value.lower() in ("all", "none"):
        return list(range(1, n + 1)) if value.lower() == "all" else []
    if isinstance(value, list) and all(isinstance(x, int) and not isinstance(x, bool) for x in value):
        bad = [x for x in value if not 1 <= x <= n]
        if bad:
            problems.append(f"{where}: {bad} out of range 1..{n}")
        return sorted(set(x for x in value if 1 <= x <= n))
    problems.append(f'{where}: expected "all", "none" or a list of numbers 1..{n}')
    return []


def _build(data: dict, problems: list[str], warnings: list[str]) -> RigConfig | None:
    _unknown("(top level)", data, {"rig", "panels", "cameras", "strobe"}, problems)
    rig = data.get("rig", {})
    if not isinstance(rig, dict):
        problems.append("rig: expected a table [rig]")
        rig = {}
    _unknown("rig", rig, {"name", "port", "watchdog_ms", "safe_lights", "strobe_pin"}, problems)
    name = _get("rig", rig, "name", str, problems, default="rig")
    port = _get("rig", rig, "port", str, problems, default=None)
    wd = _get("rig", rig, "watchdog_ms", int, problems, default=2000,
              check=lambda v: v == 0 or P.WDOG_MS_MIN <= v <= P.WDOG_MS_MAX,
              hint=f"0 (off) or {P.WDOG_MS_MIN}..{P.WDOG_MS_MAX} ms")
    safe = _numbers("rig.safe_lights", rig.get("safe_lights", "none"), P.N_PANELS, problems)
    strobe_pin = _get("rig", rig, "strobe_pin", str, problems, default="D9",
                      check=lambda v: v in UNO_PINS, hint="an Uno pin D2..D13 or A0..A5")

    pins_used: dict[str, str] = {}
    if strobe_pin:
        pins_used[strobe_pin] = "the strobe"

    def take_pin(where: str, pin: str | None) -> None:
        if pin is None:
            return
        if pin in pins_used:
            problems.append(f"{where}.pin: {pin} is already used by {pins_used[pin]}")
        pins_used[pin] = where

    panels: list[Panel] = []
    raw_panels = data.get("panels", [])
    if not isinstance(raw_panels, list):
        problems.append("panels: expected an array of tables [[panels]]")
        raw_panels = []
    for i, t in enumerate(raw_panels):
        where = f"panels[{i}]"
        if not isinstance(t, dict):
            problems.append(f"{where}: expected a table")
            continue
        _unknown(where, t, {"number", "name", "pin"}, problems)
        num = _get(where, t, "number", int, problems, check=lambda v: 1 <= v <= P.N_PANELS,
                   hint=f"1..{P.N_PANELS}")
        pname = _get(where, t, "name", str, problems, default=f"panel {num}")
        pin = _get(where, t, "pin", str, problems, check=lambda v: v in UNO_PINS,
                   hint="an Uno pin D2..D13 or A0..A5")
        take_pin(where, pin)
        if num is not None and pin is not None:
            panels.append(Panel(num, pname, pin))
    nums = [p.number for p in panels]
    for dup in sorted({x for x in nums if nums.count(x) > 1}):
        problems.append(f"panels: number {dup} is used twice")
    if len(raw_panels) != P.N_PANELS:
        problems.append(f"panels: the rig has {P.N_PANELS} panels, the file lists {len(raw_panels)}")

    cameras: list[Camera] = []
    raw_cams = data.get("cameras", [])
    if not isinstance(raw_cams, list):
        problems.append("cameras: expected an array of tables [[cameras]]")
        raw_cams = []
    for i, t in enumerate(raw_cams):
        where = f"cameras[{i}]"
        if not isinstance(t, dict):
            problems.append(f"{where}: expected a table")
            continue
        _unknown(where, t, {"number", "name", "pair", "side", "filtered", "pin",
                            "trigger_width_ms", "trigger_polarity"}, problems)
        num = _get(where, t, "number", int, problems, check=lambda v: 1 <= v <= P.N_CAMERAS,
                   hint=f"1..{P.N_CAMERAS}")
        cname = _get(where, t, "name", str, problems, default=f"camera {num}")
        pair = _get(where, t, "pair", int, problems, check=lambda v: 1 <= v <= P.N_CAMERAS // 2,
                    hint=f"stereo pair 1..{P.N_CAMERAS // 2}")
        side = _get(where, t, "side", str, problems, check=lambda v: v in ("left", "right"),
                    hint="left or right")
        filtered = _get(where, t, "filtered", bool, problems, default=False)
        pin = _get(where, t, "pin", str, problems, check=lambda v: v in UNO_PINS,
                   hint="an Uno pin D2..D13 or A0..A5")
        take_pin(where, pin)
        width = _get(where, t, "trigger_width_ms", int, problems, default=100,
                     check=lambda v: P.TRIG_WIDTH_MS_MIN <= v <= P.TRIG_WIDTH_MS_MAX,
                     hint=f"{P.TRIG_WIDTH_MS_MIN}..{P.TRIG_WIDTH_MS_MAX} ms")
        pol = _get(where, t, "trigger_polarity", str, problems, default="high",
                   check=lambda v: v in ("high", "low"), hint="high or low")
        if None not in (num, pair, side, pin, width, pol):
            cameras.append(Camera(num, cname, pair, side, bool(filtered), pin, width, pol == "high"))
    nums = [c.number for c in cameras]
    for dup in sorted({x for x in nums if nums.count(x) > 1}):
        problems.append(f"cameras: number {dup} is used twice")
    if len(raw_cams) != P.N_CAMERAS:
        problems.append(f"cameras: the rig has {P.N_CAMERAS} cameras, the file lists {len(raw_cams)}")
    by_pair: dict[int, list[Camera]] = {}
    for c in cameras:
        by_pair.setdefault(c.pair, []).append(c)
    for pair, cams in sorted(by_pair.items()):
        sides = sorted(c.side for c in cams)
        if sides != ["left", "right"]:
            problems.append(f"cameras: stereo pair {pair} needs one left and one right camera, "
                            f"has {sides}")
        elif sum(c.filtered for c in cams) != 1:
            warnings.append(f"stereo pair {pair}: expected exactly one camera behind the colour "
                            f"filter, found {sum(c.filtered for c in cams)}")

    strobe = data.get("strobe", {})
    if not isinstance(strobe, dict):
        problems.append("strobe: expected a table [strobe]")
        strobe = {}
    _unknown("strobe", strobe, {"default", "presets"}, problems)
    presets: dict[str, StrobePreset] = {}
    raw_presets = strobe.get("presets", {})
    if not isinstance(raw_presets, dict) or not raw_presets:
        problems.append("strobe.presets: at least one preset is needed ([strobe.presets.NAME])")
        raw_presets = {}
    for pname, t in raw_presets.items():
        where = f"strobe.presets.{pname}"
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", pname):
            problems.append(f"{where}: preset names use letters, digits, '_', '-', '.'")
        if not isinstance(t, dict):
            problems.append(f"{where}: expected a table")
            continue
        _unknown(where, t, {"freq_hz", "width_us", "phase_us", "count"}, problems)
        f = _get(where, t, "freq_hz", (int, float), problems)
        w = _get(where, t, "width_us", int, problems)
        ph = _get(where, t, "phase_us", int, problems, default=0)
        n = _get(where, t, "count", int, problems, default=0)
        if None in (f, w, ph, n):
            continue
        try:
            P.strobe_cfg(f, w, ph, n)
        except ValueError as exc:
            problems.append(f"{where}: {exc}")
            continue
        presets[pname] = StrobePreset(pname, float(f), w, ph, n)
    default = strobe.get("default", next(iter(presets), ""))
    if presets and default not in presets:
        problems.append(f"strobe.default: {default!r} is not one of the presets "
                        f"({', '.join(presets)})")
    if problems:
        return None
    return RigConfig(name=name, panels=sorted(panels, key=lambda p: p.number),
                     cameras=sorted(cameras, key=lambda c: c.number), presets=presets,
                     default_preset=default, port=port, watchdog_ms=wd, safe_lights=safe,
                     strobe_pin=strobe_pin)
