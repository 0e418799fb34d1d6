"""Cached chart and board measurements: a second calibration run does not decode its footage again.

Decoding a camera's chart video and finding the chart (radiometric calibration), or decoding every
flash of a board recording and detecting the ChArUco corners (geometric calibration), is most of a
calibration run's time; the solve after it is seconds. Supervisors re-run the solve often (another
threshold, an excluded patch, one camera re-filmed), so each measurement is kept in the session:

* one file per measured subject, ``pipeline/cache/<kind>/<subject>.npz`` — arrays only, read back
  with ``np.load(..., allow_pickle=False)`` (a session is shared data: never unpickle it), written
  atomically (:func:`studio.session.atomic.atomic_path`), so a killed run leaves the old entry or
  the new one;
* keyed, like the pipeline's steps (:mod:`studio.app.pipeline`), by the SHA-256 of the kind, the
  measuring code's version, the content digests of the files read
  (:class:`studio.session.digests.DigestCache`: size + mtime cached) and the measurement's
  parameters. A changed video, parameter or code version gives another key: the entry is not
  used, the subject is measured again and its entry replaced. A damaged or foreign entry is
  treated as missing (it is only a cache).

Bump a measurer's ``VERSION`` whenever what it computes from the same inputs changes.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from studio.session import Session
from studio.session.atomic import write_bytes_atomic
from studio.session.digests import DigestCache

__all__ = ["CACHE_DIR", "MeasurementCache"]

CACHE_DIR = "pipeline/cache"
_KEY = "__key__"
_META = "__meta__"


def _safe(name: str) -> str:
    """A subject name as a file name (camera and chart ids are plain; anything else is escaped)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


class MeasurementCache:
    """The cached measurements of one ``kind`` ("chart", "board") in a session (module docstring)."""

    def __init__(self, session: Session, kind: str, version: int):
        self.session = session
        self.kind = kind
        self.version = int(version)
        self.folder = Path(session.root) / CACHE_DIR / kind

    def key(self, files: list[str], params: dict[str, Any]) -> str:
        """SHA-256 of the kind, version, the session-relative ``files``' digests and ``params``
        (JSON-able: numbers, strings, lists, dicts)."""
        digests = DigestCache(self.session.root)
        payload = {"kind": self.kind, "version": self.version, "params": params,
                   "inputs": [[f, digests.digest(f)] for f in files]}
        digests.save()
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def path(self, subject: str) -> Path:
        return self.folder / f"{_safe(subject)}.npz"

    def load(self, subject: str, key: str) -> tuple[dict[str, np.ndarray], dict] | None:
        """The arrays and metadata stored for ``subject`` under ``key``; None when there is no entry,
        it was made from other inputs, or it cannot be read."""
        try:
            with np.load(self.path(subject), allow_pickle=False) as z:
                if _KEY not in z.files or str(z[_KEY]) != key:
                    return None
                arrays = {k: z[k] for k in z.files if k not in (_KEY, _META)}
                meta = json.loads(str(z[_META])) if _META in z.files else {}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        return arrays, meta

    def save(self, subject: str, key: str, arrays: dict[str, np.ndarray], meta: dict | None = None) -> None:
        """Store ``arrays`` (numeric or fixed-width string arrays, no objects) and JSON ``meta``
        for ``subject`` under ``key``, atomically, replacing its previous entry."""
        buf = io.BytesIO()
        clean = {k: np.asarray(v) for k, v in arrays.items()}
        bad = [k for k, v in clean.items() if v.dtype == object]
        if bad:
            raise TypeError(f"object arrays cannot be cached without pickle: {bad}")
        np.savez(buf, **clean, **{_KEY: np.array(key), _META: np.array(json.dumps(meta or {}, allow_nan=False))})
        write_bytes_atomic(self.path(subject), buf.getvalue())
