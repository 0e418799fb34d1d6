"""``studio gui``: open the desktop application (the same as ``studio`` with no arguments)."""

from __future__ import annotations

import os
import sys


def open_gui(setup=None) -> int:
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY") \
            and os.environ.get("QT_QPA_PLATFORM") not in ("offscreen", "minimal", "vnc"):
        print("studio: no display found (DISPLAY is unset). Run under a desktop session, or use "
              "`xvfb-run studio`, or the headless commands (`studio --help`).", file=sys.stderr)
        return 2
    from studio.gui.app import run_gui

    return run_gui(setup)


def register(sub) -> None:
    p = sub.add_parser("gui", help="open the desktop application (default with no arguments)")
    p.set_defaults(func=lambda args: open_gui())
