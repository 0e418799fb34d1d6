"""pyserial handler for ``sim://NAME[?latency_ms=..&drop=..&garbage=..&seed=..&reset_on_unplug=0|1]``.

Reaches the in-process emulated board :func:`studio.rig.sim.device` ``(NAME)``. Query options set
the device's faults when the port opens: ``latency_ms`` (reply delay, ms), ``drop`` (probability
that a byte is lost, either direction), ``garbage`` (probability that random bytes precede a
line from the device), ``seed`` (random generator), ``reset_on_unplug`` (a replugged board boots
afresh, like a USB-powered Uno; default 1). An unplugged device makes reads and writes raise
:class:`serial.SerialException`, as a vanished ``/dev/ttyACM0`` does.
"""

from __future__ import annotations

import time
import urllib.parse

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, to_bytes

from studio.rig import sim


class Serial(SerialBase):
    """A serial port onto an emulated rig board."""

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:
            raise SerialException("Port is already open.")
        name, options = self._parse(self._port)
        dev = sim.device(name)
        with dev.cond:
            if "seed" in options:
                dev.rng.seed(int(options["seed"]))
            if "latency_ms" in options:
                dev.faults.latency_s = float(options["latency_ms"]) / 1000.0
            if "drop" in options:
                dev.faults.drop = float(options["drop"])
            if "garbage" in options:
                dev.faults.garbage = float(options["garbage"])
            if "reset_on_unplug" in options:
                dev.reset_on_unplug = options["reset_on_unplug"] not in ("0", "false", "no")
            if not dev.plugged:
                raise SerialException(f"could not open port {self._port}: device unplugged")
            self._dev = dev
            self._generation = dev.generation
            self._cancel = False
        self.is_open = True

    @staticmethod
    def _parse(url: str) -> tuple[str, dict[str, str]]:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "sim":
            raise SerialException(f"expected a sim:// URL, got {url!r}")
        name = (parts.netloc + parts.path).strip("/") or "rig"
        options = {}
        for key, values in urllib.parse.parse_qs(parts.query).items():
            if key not in ("latency_ms", "drop", "garbage", "seed", "reset_on_unplug"):
                raise ValueError(f"unknown sim:// option {key!r} in {url!r}")
            options[key] = values[0]
        return name, options

    def from_url(self, url: str) -> str:
        self._parse(url)
        return url

    def close(self) -> None:
        self.is_open = False

    def _reconfigure_port(self) -> None:
        pass

    def _check(self) -> "sim.SimDevice":
        if not self.is_open:
            raise PortNotOpenError()
        dev = self._dev
        if not dev.plugged or dev.generation != self._generation:
            raise SerialException(f"{self._port}: device disconnected (unplugged)")
        return dev

    @property
    def in_waiting(self) -> int:
        dev = self._check()
        with dev.cond:
            return dev.ready_bytes(dev.clock())

    def read(self, size: int = 1) -> bytes:
        dev = self._check()
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        out = bytearray()
        with dev.cond:
            while len(out) < size:
                self._check()
                now = dev.clock()
                dev.ready_bytes(now)
                out += dev.take(size - len(out), now)
                if len(out) >= size:
                    break
                if self._cancel:  # cancel_read() from another thread (sticky until seen)
                    self._cancel = False
                    break
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    break
                nxt = dev.next_release()
                wait = remaining
                if nxt is not None:
                    wait = max(0.0, nxt - now) if wait is None else min(wait, max(0.0, nxt - now))
                # wake at least every 10 ms: the device's timers (watchdog, counted strobe) may
                # produce events that no write announces
                dev.cond.wait(0.01 if wait is None else min(wait, 0.01))
        return bytes(out)

    def cancel_read(self) -> None:
        """Make a blocked :meth:`read` return now (from another thread)."""
        self._cancel = True
        dev = getattr(self, "_dev", None)
        if dev is not None:
            with dev.cond:
                dev.cond.notify_all()

    def write(self, data) -> int:
        dev = self._check()
        data = to_bytes(data)
        with dev.cond:
            self._check()
            dev.host_write(data)
        return len(data)

    def reset_input_buffer(self) -> None:
        dev = self._check()
        with dev.cond:
            now = dev.clock()
            dev.take(dev.ready_bytes(now), now)

    def reset_output_buffer(self) -> None:
        self._check()

    @property
    def out_waiting(self) -> int:
        return 0

    def _update_break_state(self) -> None:
        pass

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True
