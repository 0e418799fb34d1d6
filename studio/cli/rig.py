"""``studio rig``: drive the capture rig from a shell; results are printed as JSON.

Examples::

    studio rig ports                                  # where is the board?
    studio rig --port /dev/ttyACM0 status
    studio rig --port sim://demo lights on 1,2,3
    studio rig strobe start --preset ntsc-60i         # port from --port, $STUDIO_RIG_PORT,
    studio rig take start --name t01 --expression smile   # the config's [rig] port, or discovery
    studio rig emulate                                # real firmware in simavr; prints its port

One-shot commands leave the rig as they set it: they neither arm the firmware's host watchdog
nor send the safe state on exit (a script that lights the panels wants them to stay lit). A real
Uno reboots when its port opens (DTR): see docs/rig-protocol.md for disabling the auto-reset.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

from studio.cli import CliError


def _print(obj) -> None:
    json.dump(obj, sys.stdout, indent=2, default=str)
    sys.stdout.write("\n")
    sys.stdout.flush()


def register(sub) -> None:
    p = sub.add_parser("rig", help="control the rig: lights, strobe, cameras, takes; emulator",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("--port", help="serial port URL: /dev/ttyACM0, the emulator's pty, "
                   "socket://host:port, sim://NAME (default: $STUDIO_RIG_PORT, the config's port, "
                   "or the first Arduino found)")
    p.add_argument("--config", help="rig configuration TOML (default: the built-in rig)")
    p.add_argument("--log", help="session folder or file for the rig log (JSON lines)")
    p.add_argument("--timeout", type=float, default=0.3,
                   help="seconds to wait for each reply before resending (default 0.3)")
    acts = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    acts.add_parser("ports", help="list candidate ports (JSON)")
    acts.add_parser("hello", help="firmware version, board and pin map")
    acts.add_parser("status", help="the rig's state (JSON)")
    a = acts.add_parser("ping", help="round-trip time")
    a.add_argument("--count", type=int, default=10)
    a = acts.add_parser("lights", help="panels on/off")
    a.add_argument("state", choices=["on", "off"])
    a.add_argument("sel", nargs="?", default="all", help="all, or panel numbers like 1,3,5")
    a = acts.add_parser("strobe", help="strobe configure/start/stop")
    a.add_argument("op", choices=["start", "stop", "set"])
    a.add_argument("--preset", help="a strobe preset of the rig config")
    a.add_argument("--freq", type=float, help="frequency, Hz (1-200)")
    a.add_argument("--width", type=int, help="pulse width, µs")
    a.add_argument("--phase", type=int, default=None, help="first pulse delay after start, µs")
    a.add_argument("--count", type=int, default=None, help="pulses (0 = until stopped)")
    a = acts.add_parser("record", help="camera recording start/stop")
    a.add_argument("op", choices=["start", "stop"])
    a.add_argument("sel", nargs="?", default="all", help="all, or camera numbers like 1,2")
    a = acts.add_parser("trigger", help="trigger pulse: fire, shape")
    a.add_argument("op", choices=["fire", "shape", "get"])
    a.add_argument("sel", nargs="?", default="all")
    a.add_argument("--width", type=int, help="pulse width, ms (1-2000)")
    a.add_argument("--polarity", choices=["high", "low"], default="high")
    a = acts.add_parser("take", help="start take = record all, lead-in, strobe on; stop take = strobe "
                        "off, tail, record stop (studio.rig.takes)")
    a.add_argument("op", choices=["start", "stop"])
    a.add_argument("--name", default="")
    a.add_argument("--expression", default="")
    a.add_argument("--preset", help="strobe preset of the rig config (default: its default preset)")
    a.add_argument("--lead", type=float, default=None, help="s between record start and strobe start (default 0.4)")
    a.add_argument("--tail", type=float, default=None, help="s between strobe stop and record stop (default 0.2)")
    a = acts.add_parser("watchdog", help="host watchdog timeout, ms (0 = off)")
    a.add_argument("ms", type=int)
    acts.add_parser("safe", help="safe state now: strobe off, safe lights, triggers released")
    acts.add_parser("reset", help="firmware state back to power-on defaults")
    a = acts.add_parser("emulate", help="run the real firmware in simavr and print its port")
    a.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per second (1 = real time; 0 = as fast as possible)")
    a.add_argument("--pinlog", help="write every pin edge (cycle, pin, level) to this file")
    a.add_argument("--link", help="symlink to the pty (default: the path `studio rig ports` finds)")
    a.add_argument("--for", dest="duration", type=float, default=0.0,
                   help="stop after this many seconds (default: until Ctrl-C)")
    p.set_defaults(func=run)


def _config(args):
    from studio.rig.config import RigConfigError, load_config

    try:
        return load_config(args.config)
    except RigConfigError as exc:
        raise CliError(str(exc)) from None


def _resolve_port(args, cfg) -> str:
    if args.port:
        return args.port
    if os.environ.get("STUDIO_RIG_PORT"):
        return os.environ["STUDIO_RIG_PORT"]
    if cfg.port:
        return cfg.port
    from studio.rig.discovery import discover

    boards = [c for c in discover(include_emulators=True) if c.kind in ("arduino", "emulator")]
    if boards:
        return boards[0].url
    raise CliError("no rig found: plug the board in, or pass --port (e.g. --port sim://demo, or "
                   "the port `studio rig emulate` prints); `studio rig ports` lists candidates")


def run(args) -> int:
    if args.action == "ports":
        from studio.rig.discovery import discover

        _print([{"url": c.url, "description": c.description, "kind": c.kind,
                 "vid": c.vid, "pid": c.pid} for c in discover()])
        return 0
    if args.action == "emulate":
        return _emulate(args)
    cfg = _config(args)
    url = _resolve_port(args, cfg)
    from studio.rig import protocol as P
    from studio.rig.client import RigClient, RigError

    client = RigClient(url, reply_timeout=args.timeout, watchdog_ms=None, safe_on_close=False,
                       heartbeat_s=5.0, log=args.log, expected_pins=cfg.expected_pins(),
                       backoff=(0.2, 0.2))
    if url.startswith("sim://") and args.action not in ("hello", "status", "ping"):
        print(f"studio rig: note: {url.split('?')[0]} is an emulator inside this command: what it sets is "
              "gone when the command ends (a later `status` starts from power-on). For a rig that keeps "
              "its state between commands run `studio rig emulate` (the real firmware) and use its port.",
              file=sys.stderr)
    client.start()
    try:
        if not client.wait_ready(client.handshake_timeout + 2.0, first_attempt_only=True):
            raise CliError(f"cannot reach the rig at {url}: {client.state.value}: "
                           f"{client.detail.split('; re')[0]}")
        for w in client.warnings:
            print(f"studio rig: warning: {w}", file=sys.stderr)
        return _act(args, cfg, client, P)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    except RigError as exc:
        raise CliError(str(exc)) from None
    finally:
        client.close()


def _act(args, cfg, client, P) -> int:
    act = args.action
    if act == "hello":
        h = client.hello
        _print({"port": client.url, "protocol": h.proto, "firmware": h.fw, "board": h.board,
                "mcu": h.mcu, "f_cpu_hz": h.f_cpu, "panels": h.panels, "cameras": h.cameras,
                "pins": {"strobe": h.strobe_pin, "panels": list(h.panel_pins),
                         "cameras": list(h.camera_pins)}, "warnings": client.warnings})
    elif act == "status":
        out = client.read_status().to_dict()
        out["port"] = client.url
        out["firmware"] = client.hello.fw
        out["trigger"] = {"width_ms": client.trigger_widths_ms,
                          "active_low": P.mask_to_numbers(client.trigger_active_low, P.N_CAMERAS)}
        _print(out)
    elif act == "ping":
        rtts = [client.ping() * 1000 for _ in range(max(1, args.count))]
        _print({"port": client.url, "count": len(rtts), "rtt_ms": {
            "min": round(min(rtts), 3), "mean": round(sum(rtts) / len(rtts), 3),
            "max": round(max(rtts), 3)}})
    elif act == "lights":
        r = client.call(P.light(args.sel, args.state == "on"))
        _print({"lights": P.mask_to_numbers(r.int("lights"), P.N_PANELS)})
    elif act == "strobe":
        if args.op in ("start", "set"):
            cmd = _strobe_cmd(args, cfg, P)
            if cmd is not None:
                r = client.call(cmd)
                plan = {k: int(v) for k, v in r.fields.items()}
            else:
                plan = None
            if args.op == "start":
                r = client.call(P.strobe_start())
                _print({"strobe": "running", "configured": plan,
                        "device_t_us": int(r.fields["t"]) if "t" in r.fields else None,
                        "already": "already" in r.fields})
            else:
                _print({"strobe": "configured", "configured": plan})
        else:
            r = client.call(P.strobe_stop())
            _print({"strobe": "stopped", "pulses": int(r.fields["pulses"])})
    elif act == "record":
        cmd = P.rec_start(args.sel) if args.op == "start" else P.rec_stop(args.sel)
        r = client.call(cmd)
        _print({"recording": P.mask_to_numbers(r.int("rec"), P.N_CAMERAS),
                "pulsed": P.mask_to_numbers(r.int("fired"), P.N_CAMERAS),
                "device_t_us": int(r.fields["t"])})
    elif act == "trigger":
        if args.op == "fire":
            r = client.call(P.trig_fire(args.sel))
            _print({"pulsed": P.mask_to_numbers(r.int("fired"), P.N_CAMERAS),
                    "device_t_us": int(r.fields["t"])})
        elif args.op == "shape":
            if args.width is None:
                raise CliError("trigger shape needs --width MS")
            client.call(P.trig_shape(args.sel, args.width, args.polarity == "high"))
            r = client.call(P.trig_get())
            _print({"width_ms": [int(x) for x in r.fields["width_ms"].split(",")],
                    "active_low": P.mask_to_numbers(r.int("low"), P.N_CAMERAS)})
        else:
            r = client.call(P.trig_get())
            _print({"width_ms": [int(x) for x in r.fields["width_ms"].split(",")],
                    "active_low": P.mask_to_numbers(r.int("low"), P.N_CAMERAS)})
    elif act == "take":
        from studio.rig.takes import LEAD_S, TAIL_S, ClientLink, StrobeSettings, TakeError, TakePlan, TakeRunner

        preset = args.preset or cfg.default_preset
        if preset not in cfg.presets:
            raise CliError(f"no strobe preset {preset!r}; the config has: " + ", ".join(cfg.presets))
        p = cfg.presets[preset]
        plan = TakePlan(args.name, args.expression, StrobeSettings(p.freq_hz, p.width_us, p.phase_us),
                        lead_s=LEAD_S if args.lead is None else args.lead,
                        tail_s=TAIL_S if args.tail is None else args.tail)
        runner = TakeRunner(ClientLink(client))
        try:
            take = runner.start(plan) if args.op == "start" else runner.stop(plan)
        except TakeError as exc:
            raise CliError(str(exc)) from None
        _print({"take": args.op, **take.fields()})
    elif act == "watchdog":
        r = client.call(P.wdog(args.ms))
        _print({"watchdog_ms": int(r.fields["wdog_ms"])})
    elif act == "safe":
        r = client.call(P.safe_now())
        _print({"safe": True, "lights": P.mask_to_numbers(r.int("lights"), P.N_PANELS)})
    elif act == "reset":
        client.call(P.reset())
        _print({"reset": True})
    return 0


def _strobe_cmd(args, cfg, P):
    if args.preset:
        if args.preset not in cfg.presets:
            raise CliError(f"no strobe preset {args.preset!r}; the config has: "
                           + ", ".join(cfg.presets))
        return cfg.presets[args.preset].command()
    if args.freq is None and args.width is None and args.phase is None and args.count is None:
        return None if args.op == "start" else cfg.presets[cfg.default_preset].command()
    base = cfg.presets[cfg.default_preset]
    return P.strobe_cfg(args.freq if args.freq is not None else base.freq_hz,
                        args.width if args.width is not None else base.width_us,
                        args.phase if args.phase is not None else base.phase_us,
                        args.count if args.count is not None else base.count)


def _emulate(args) -> int:
    from studio.rig.discovery import RuntimeDirError, emulator_link_path
    from studio.rig.emulator import EmulatorError, FirmwareEmulator

    try:
        link = args.link or str(emulator_link_path())
    except RuntimeDirError as exc:
        raise CliError(f"{exc} (or give the link with --link)") from None
    emu = FirmwareEmulator(speed=args.speed, pinlog=args.pinlog, link=link)
    try:
        emu.start()
    except EmulatorError as exc:
        raise CliError(str(exc)) from None
    stop = threading.Event()

    def on_signal(signum, frame):
        stop.set()

    old = signal.signal(signal.SIGTERM, on_signal)
    _print({"port": emu.port, "link": link, "firmware": str(emu.build.elf),
            "pinlog": args.pinlog, "speed": args.speed,
            "hint": f"studio rig --port {link} status   (Ctrl-C stops the emulator)"})
    try:
        deadline = time.monotonic() + args.duration if args.duration else None
        while not stop.is_set() and emu.alive:
            if deadline and time.monotonic() >= deadline:
                break
            stop.wait(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        code = emu.stop()
    if code not in (0, None, -signal.SIGTERM):
        raise CliError(f"the emulator exited with code {code}")
    return 0
