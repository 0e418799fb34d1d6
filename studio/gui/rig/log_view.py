"""The live rig log: requests, replies, events, noise and state changes (heartbeats on demand)."""

from __future__ import annotations

import time
from html import escape

from PySide6.QtWidgets import QCheckBox, QGroupBox, QHBoxLayout, QLabel, QPlainTextEdit, QVBoxLayout

from studio.gui.rig.widgets import GREY


class RigLogView(QGroupBox):
    def __init__(self):
        super().__init__("Rig log")
        lay = QVBoxLayout(self)
        head = QHBoxLayout()
        self.path_label = QLabel("")
        self.path_label.setStyleSheet(f"color:{GREY};")
        self.show_heartbeats = QCheckBox("show heartbeats")
        head.addWidget(self.path_label, 1)
        head.addWidget(self.show_heartbeats)
        lay.addLayout(head)
        self.view = QPlainTextEdit()
        self.view.setReadOnly(True)
        self.view.setMaximumBlockCount(2000)
        self.view.setStyleSheet("font-family:monospace; font-size:11px;")
        self.view.setMinimumHeight(60)
        lay.addWidget(self.view)
        self._internal_ids: set[int] = set()

    def append(self, text: str, colour: str | None = None) -> None:
        self.view.appendHtml(f'<span style="color:{colour}">{escape(text)}</span>' if colour else escape(text))

    def record(self, rec: dict) -> None:
        """Show one rig-log record (heartbeat STATUS/PING and their replies only on demand)."""
        kind = rec.get("kind")
        t = rec.get("t", time.time())
        stamp = time.strftime("%H:%M:%S", time.localtime(t)) + f".{int((t % 1) * 1000):03d}"
        heart = self.show_heartbeats.isChecked()
        if kind == "tx":
            verb = rec.get("line", "").split("*")[0].split(" ")[1:2]
            if rec.get("internal") and verb in (["STATUS"], ["PING"]):
                self._internal_ids.add(rec.get("id"))
                if len(self._internal_ids) > 1000:
                    self._internal_ids.clear()
                if not heart:
                    return
            resend = f"  (resend {rec['attempt']})" if rec.get("attempt", 1) > 1 else ""
            self.append(f"{stamp} → {rec.get('line', '')}{resend}")
        elif kind == "rx":
            if rec.get("type") == "reply" and rec.get("id") in self._internal_ids:
                self._internal_ids.discard(rec.get("id"))
                if not heart:
                    return
            colour = "#388bfd" if rec.get("type") == "event" else ("#f85149" if rec.get("ok") is False else None)
            self.append(f"{stamp} ← {rec.get('line', '')}", colour)
        elif kind == "rx-bad":
            self.append(f"{stamp} ⚠ noise: {rec.get('bytes', '')!r} ({rec.get('error')})", "#d29922")
        elif kind == "state":
            self.append(f"{stamp} ■ {rec.get('state')}: {rec.get('detail', '')}", GREY)
        elif kind == "take":
            self.append(f"{stamp} {'▶' if rec.get('action') == 'start' else '■'} take {rec.get('name') or '(unnamed)'} "
                        f"· {rec.get('expression') or '—'} {rec.get('action')}", "#2ea043")
        elif kind == "note":
            self.append(f"{stamp} {rec.get('message', '')}", "#d29922")
