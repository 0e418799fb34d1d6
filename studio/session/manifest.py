"""The session manifest: what a capture session holds, as versioned JSON (``session.json``).

A session folder looks like (names below ``takes/`` and ``calibration/`` are the studio's
convention; only the manifest's paths are authoritative)::

    session.json                     this manifest
    rig-log.jsonl                    the rig log (studio.rig.riglog record format)
    takes/<take>/<camera>.mp4        one H.264 video per camera and take
    calibration/charts/<chart>/<camera>.mp4     colour charts filmed by every camera
    calibration/multispectral/<chart>/...png    33 bands × exposures of the charts
    calibration/board/pair<k>/<camera>.mp4      ChArUco board moved through the volume
    calibration/board/rig/<camera>.mp4          the board held where every pair sees it (pair 0)
    derived/...                      artifacts written by later stages

Schema (``schema_version`` 1)::

    {"format": "studio.session", "schema_version": 1, "name": str, "created": ISO-8601,
     "source": {"kind": "capture" | "synthetic", ...free fields},
     "rig": {"name": str, "frame_rate": Hz,
             "cameras": [{"id", "number", "pair", "side": "left"|"right", "filter": str|null,
                          "model", "resolution": [w, h], "frame_rate", "tone_curve"}],
             "lights": [{"number", "name", "illuminant", "position_mm": [x, y, z] | null}],
             "strobe": {"freq_hz", "width_us", "phase_us"} | null},
     "rig_log": path | null,
     "takes": [{"name", "expression", "start": s|null, "stop": s|null,
                "videos": {camera id: {"path", "frames"}}}],
     "calibration": {
         "charts": [{"chart", "videos": {camera id: {"path", "frames"}}}],
         "multispectral": [{"chart", "camera", "bit_depth", "calibration": path | null,
                            "images": [{"band_nm", "exposure_ms", "path"}]}],
         "boards": [{"pair", "board": {...}, "videos": {camera id: {"path", "frames"}}}]},
       (a board capture's ``pair`` 0 is a rig-wide sweep: the board seen by several pairs at once,
       which links the pairs' geometric calibrations into one rig frame)
     "artifacts": [{"name", "kind", "path", "step", "created", "params": {...}}]}

Times ``start``/``stop`` are host wall-clock seconds (Unix) of the take records in the rig log.

:func:`load_manifest` validates everything and raises :class:`SessionError` listing every problem
with its location (``takes[1].videos.cam3.path: ...``): unknown format or schema version, missing
fields or wrong types, duplicate ids, a camera without its pair, a video for an unknown camera,
paths that escape the folder, and missing or unreadable files. Nothing is ever unpickled.
:func:`save_manifest` writes atomically (temp + rename).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from studio.session.atomic import write_json_atomic
from studio.session.paths import SessionPathError, check_relative, resolve_inside

__all__ = ["FORMAT", "SCHEMA_VERSION", "MANIFEST_NAME", "SessionError", "Camera", "Light",
           "Video", "Take", "ChartCapture", "MultispectralImage", "MultispectralCapture",
           "BoardCapture", "Artifact", "Rig", "Calibration", "Manifest", "load_manifest",
           "save_manifest", "manifest_path", "non_finite"]

FORMAT = "studio.session"
SCHEMA_VERSION = 1
MANIFEST_NAME = "session.json"
SIDES = ("left", "right")


class SessionError(ValueError):
    """An invalid session; ``problems`` lists each one with its location."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = list(problems)
        super().__init__(f"invalid session {source}:\n  - " + "\n  - ".join(self.problems))


# -- the data ------------------------------------------------------------------------------------
@dataclass
class Camera:
    id: str
    number: int                     # 1..8: the rig controller's trigger number
    pair: int
    side: str                       # "left" | "right"
    filter: str | None              # filter name, None for a clear camera
    model: str
    resolution: tuple[int, int]     # (width, height) px
    frame_rate: float               # Hz
    tone_curve: str = "bt709"       # the camera's nominal transfer (studio.core.transfer)


@dataclass
class Light:
    number: int
    name: str
    illuminant: str                 # a CIE illuminant name (studio.core.library.illuminant)
    position_mm: tuple[float, float, float] | None = None


@dataclass
class Video:
    path: str
    frames: int


@dataclass
class Take:
    name: str
    expression: str
    videos: dict[str, Video]
    start: float | None = None
    stop: float | None = None


@dataclass
class ChartCapture:
    chart: str
    videos: dict[str, Video]


@dataclass
class MultispectralImage:
    band_nm: float
    exposure_ms: float
    path: str


@dataclass
class MultispectralCapture:
    chart: str
    camera: str
    bit_depth: int
    images: list[MultispectralImage]
    calibration: str | None = None   # the device's factory calibration (per-band sensitivity)


@dataclass
class BoardCapture:
    pair: int                         # 0: a rig-wide sweep (several pairs see the board at once)
    board: dict[str, Any]
    videos: dict[str, Video]

    @property
    def recording(self) -> str:
        """The recording's name in the rig log and the synchronisation."""
        return "calibration-board-rig" if self.pair == 0 else f"calibration-board-pair{self.pair}"


@dataclass
class Artifact:
    name: str
    kind: str
    path: str
    step: str = ""
    created: str = ""
    params: dict[str, Any] = field(default_factory=dict)


@dataclass
class Rig:
    name: str
    frame_rate: float
    cameras: list[Camera]
    lights: list[Light] = field(default_factory=list)
    strobe: dict[str, float] | None = None

    def camera(self, camera_id: str) -> Camera:
        for c in self.cameras:
            if c.id == camera_id:
                return c
        raise KeyError(f"no camera {camera_id!r}; cameras: {[c.id for c in self.cameras]}")

    def pairs(self) -> dict[int, tuple[Camera, Camera]]:
        """Stereo pairs: pair number → (left camera, right camera)."""
        out: dict[int, dict[str, Camera]] = {}
        for c in self.cameras:
            out.setdefault(c.pair, {})[c.side] = c
        return {k: (v["left"], v["right"]) for k, v in sorted(out.items())}


@dataclass
class Calibration:
    charts: list[ChartCapture] = field(default_factory=list)
    multispectral: list[MultispectralCapture] = field(default_factory=list)
    boards: list[BoardCapture] = field(default_factory=list)


@dataclass
class Manifest:
    name: str
    rig: Rig
    takes: list[Take] = field(default_factory=list)
    calibration: Calibration = field(default_factory=Calibration)
    artifacts: list[Artifact] = field(default_factory=list)
    rig_log: str | None = None
    source: dict[str, Any] = field(default_factory=lambda: {"kind": "capture"})
    created: str = ""
    schema_version: int = SCHEMA_VERSION

    def take(self, name: str) -> Take:
        for t in self.takes:
            if t.name == name:
                return t
        raise KeyError(f"no take {name!r}; takes: {[t.name for t in self.takes]}")

    def paths(self) -> list[tuple[str, str]]:
        """Every file path in the manifest with its location, in manifest order."""
        out: list[tuple[str, str]] = []
        if self.rig_log is not None:
            out.append(("rig_log", self.rig_log))
        for i, t in enumerate(self.takes):
            out += [(f"takes[{i}].videos.{c}.path", v.path) for c, v in t.videos.items()]
        for i, ch in enumerate(self.calibration.charts):
            out += [(f"calibration.charts[{i}].videos.{c}.path", v.path) for c, v in ch.videos.items()]
        for i, ms in enumerate(self.calibration.multispectral):
            out += [(f"calibration.multispectral[{i}].images[{j}].path", im.path)
                    for j, im in enumerate(ms.images)]
            if ms.calibration is not None:
                out.append((f"calibration.multispectral[{i}].calibration", ms.calibration))
        for i, b in enumerate(self.calibration.boards):
            out += [(f"calibration.boards[{i}].videos.{c}.path", v.path) for c, v in b.videos.items()]
        out += [(f"artifacts[{i}].path", a.path) for i, a in enumerate(self.artifacts)]
        return out

    def to_dict(self) -> dict[str, Any]:
        d = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "name": self.name,
             "created": self.created or _now(), "source": self.source, "rig": asdict(self.rig),
             "rig_log": self.rig_log, "takes": [asdict(t) for t in self.takes],
             "calibration": asdict(self.calibration), "artifacts": [asdict(a) for a in self.artifacts]}
        return json.loads(json.dumps(d))  # tuples → lists, a plain JSON tree


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# -- parsing with located problems ---------------------------------------------------------------
class _Parser:
    def __init__(self) -> None:
        self.problems: list[str] = []

    def bad(self, where: str, msg: str) -> None:
        self.problems.append(f"{where}: {msg}")

    def get(self, where: str, d: Any, key: str, kind, *, optional: bool = False, default=None):
        if not isinstance(d, dict):
            return default
        if key not in d or (optional and d[key] is None):
            if not optional:
                self.bad(f"{where}.{key}" if where else key, "missing")
            return default
        v = d[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if isinstance(v, bool) and bool not in kinds:
            ok = False
        else:
            ok = isinstance(v, kinds) or (float in kinds and isinstance(v, int) and not isinstance(v, bool))
        if not ok:
            names = "/".join(k.__name__ for k in kinds)
            self.bad(f"{where}.{key}" if where else key, f"must be {names}, got {type(v).__name__} {v!r:.40}")
            return default
        return float(v) if kinds == (float,) else v

    def unknown(self, where: str, d: Any, allowed: set[str]) -> None:
        if isinstance(d, dict):
            for k in sorted(set(d) - allowed):
                self.bad(f"{where}.{k}" if where else k, "unknown field")

    def path(self, where: str, d: Any, key: str = "path") -> str:
        p = self.get(where, d, key, str, default="")
        if p:
            try:
                check_relative(p)
            except SessionPathError as exc:
                self.bad(f"{where}.{key}", str(exc))
        return p

    def videos(self, where: str, d: Any) -> dict[str, Video]:
        vids = self.get(where, d, "videos", dict, default={}) or {}
        out: dict[str, Video] = {}
        for cam, v in vids.items():
            w = f"{where}.videos.{cam}"
            if not isinstance(v, dict):
                self.bad(w, "must be an object {path, frames}")
                continue
            self.unknown(w, v, {"path", "frames"})
            frames = self.get(w, v, "frames", int, default=0)
            if frames is not None and frames < 1:
                self.bad(f"{w}.frames", f"must be ≥ 1, got {frames}")
            out[cam] = Video(self.path(w, v), int(frames or 0))
        return out


def _parse(data: Any) -> tuple[Manifest | None, list[str]]:
    P = _Parser()
    if not isinstance(data, dict):
        return None, ["the manifest must be a JSON object"]
    if data.get("format") != FORMAT:
        return None, [f"format: not a studio session (expected {FORMAT!r}, got {data.get('format')!r})"]
    version = data.get("schema_version")
    if not isinstance(version, int) or isinstance(version, bool):
        return None, [f"schema_version: must be an integer, got {version!r}"]
    if version != SCHEMA_VERSION:
        newer = " (written by a newer studio: update it)" if version > SCHEMA_VERSION else ""
        return None, [f"schema_version: unknown version {version}; this studio reads "
                      f"version {SCHEMA_VERSION}{newer}"]
    P.unknown("", data, {"format", "schema_version", "name", "created", "source", "rig", "rig_log",
                         "takes", "calibration", "artifacts"})
    name = P.get("", data, "name", str, default="")
    created = P.get("", data, "created", str, optional=True, default="")
    source = P.get("", data, "source", dict, optional=True, default={"kind": "capture"})
    rig_d = P.get("", data, "rig", dict, default={})
    P.unknown("rig", rig_d, {"name", "frame_rate", "cameras", "lights", "strobe"})
    cameras: list[Camera] = []
    for i, c in enumerate(P.get("rig", rig_d, "cameras", list, default=[]) or []):
        w = f"rig.cameras[{i}]"
        if not isinstance(c, dict):
            P.bad(w, "must be an object")
            continue
        P.unknown(w, c, {"id", "number", "pair", "side", "filter", "model", "resolution", "frame_rate",
                         "tone_curve"})
        res = P.get(w, c, "resolution", list, default=[0, 0])
        if not (isinstance(res, list) and len(res) == 2 and all(isinstance(x, int) and x > 0 for x in res)):
            P.bad(f"{w}.resolution", f"must be [width, height] in pixels, got {res!r}")
            res = [0, 0]
        side = P.get(w, c, "side", str, default="")
        if side and side not in SIDES:
            P.bad(f"{w}.side", f"must be 'left' or 'right', got {side!r}")
        rate = P.get(w, c, "frame_rate", float, default=0.0)
        if rate is not None and not (0 < rate <= 1000):
            P.bad(f"{w}.frame_rate", f"must be in (0, 1000] Hz, got {rate}")
        cameras.append(Camera(P.get(w, c, "id", str, default=f"?{i}"), P.get(w, c, "number", int, default=0),
                              P.get(w, c, "pair", int, default=0), side,
                              P.get(w, c, "filter", str, optional=True, default=None),
                              P.get(w, c, "model", str, default=""), (res[0], res[1]), rate or 0.0,
                              P.get(w, c, "tone_curve", str, optional=True, default="bt709")))
    lights: list[Light] = []
    for i, li in enumerate(P.get("rig", rig_d, "lights", list, optional=True, default=[]) or []):
        w = f"rig.lights[{i}]"
        if not isinstance(li, dict):
            P.bad(w, "must be an object")
            continue
        P.unknown(w, li, {"number", "name", "illuminant", "position_mm"})
        pos = P.get(w, li, "position_mm", list, optional=True, default=None)
        if pos is not None and not (len(pos) == 3 and all(isinstance(x, (int, float)) for x in pos)):
            P.bad(f"{w}.position_mm", "must be [x, y, z] in mm")
            pos = None
        lights.append(Light(P.get(w, li, "number", int, default=0), P.get(w, li, "name", str, default=""),
                            P.get(w, li, "illuminant", str, default=""), tuple(pos) if pos else None))
    rig = Rig(P.get("rig", rig_d, "name", str, default=""), P.get("rig", rig_d, "frame_rate", float, default=0.0),
              cameras, lights, P.get("rig", rig_d, "strobe", dict, optional=True, default=None))
    _check_rig(P, rig)
    known = {c.id for c in cameras}

    def check_cams(where: str, videos: dict[str, Video]) -> None:
        for cam in videos:
            if cam not in known:
                P.bad(f"{where}.videos.{cam}", f"unknown camera {cam!r} (rig cameras: {sorted(known)})")

    takes: list[Take] = []
    names: set[str] = set()
    for i, t in enumerate(P.get("", data, "takes", list, optional=True, default=[]) or []):
        w = f"takes[{i}]"
        if not isinstance(t, dict):
            P.bad(w, "must be an object")
            continue
        P.unknown(w, t, {"name", "expression", "videos", "start", "stop"})
        tn = P.get(w, t, "name", str, default="")
        if tn in names:
            P.bad(f"{w}.name", f"duplicate take name {tn!r}")
        names.add(tn)
        videos = P.videos(w, t)
        check_cams(w, videos)
        start = P.get(w, t, "start", float, optional=True)
        stop = P.get(w, t, "stop", float, optional=True)
        if start is not None and stop is not None and stop < start:
            P.bad(w, f"stop ({stop}) is before start ({start})")
        takes.append(Take(tn, P.get(w, t, "expression", str, default=""), videos, start, stop))
    cal_d = P.get("", data, "calibration", dict, optional=True, default={}) or {}
    P.unknown("calibration", cal_d, {"charts", "multispectral", "boards"})
    cal = Calibration()
    for i, ch in enumerate(P.get("calibration", cal_d, "charts", list, optional=True, default=[]) or []):
        w = f"calibration.charts[{i}]"
        P.unknown(w, ch, {"chart", "videos"})
        videos = P.videos(w, ch)
        check_cams(w, videos)
        cal.charts.append(ChartCapture(P.get(w, ch, "chart", str, default=""), videos))
    for i, ms in enumerate(P.get("calibration", cal_d, "multispectral", list, optional=True, default=[]) or []):
        w = f"calibration.multispectral[{i}]"
        P.unknown(w, ms, {"chart", "camera", "bit_depth", "images", "calibration"})
        images = []
        for j, im in enumerate(P.get(w, ms, "images", list, default=[]) or []):
            wj = f"{w}.images[{j}]"
            P.unknown(wj, im, {"band_nm", "exposure_ms", "path"})
            band = P.get(wj, im, "band_nm", float, default=0.0)
            expo = P.get(wj, im, "exposure_ms", float, default=0.0)
            if expo is not None and expo <= 0:
                P.bad(f"{wj}.exposure_ms", f"must be > 0, got {expo}")
            images.append(MultispectralImage(band or 0.0, expo or 0.0, P.path(wj, im)))
        depth = P.get(w, ms, "bit_depth", int, default=16)
        if depth is not None and not 8 <= depth <= 16:
            P.bad(f"{w}.bit_depth", f"must be 8..16, got {depth}")
        calib = P.path(w, ms, "calibration") if ms.get("calibration") is not None else None
        cal.multispectral.append(MultispectralCapture(P.get(w, ms, "chart", str, default=""),
                                                      P.get(w, ms, "camera", str, default=""),
                                                      depth or 16, images, calib))
    pairs = {c.pair for c in cameras}
    for i, b in enumerate(P.get("calibration", cal_d, "boards", list, optional=True, default=[]) or []):
        w = f"calibration.boards[{i}]"
        P.unknown(w, b, {"pair", "board", "videos"})
        pair = P.get(w, b, "pair", int, default=0)
        if pair not in pairs and pair != 0:
            P.bad(f"{w}.pair", f"no stereo pair {pair} in the rig (0: a rig-wide sweep)")
        videos = P.videos(w, b)
        check_cams(w, videos)
        cal.boards.append(BoardCapture(pair or 0, P.get(w, b, "board", dict, default={}) or {}, videos))
    artifacts = []
    for i, a in enumerate(P.get("", data, "artifacts", list, optional=True, default=[]) or []):
        w = f"artifacts[{i}]"
        P.unknown(w, a, {"name", "kind", "path", "step", "created", "params"})
        artifacts.append(Artifact(P.get(w, a, "name", str, default=""), P.get(w, a, "kind", str, default=""),
                                  P.path(w, a), P.get(w, a, "step", str, optional=True, default=""),
                                  P.get(w, a, "created", str, optional=True, default=""),
                                  P.get(w, a, "params", dict, optional=True, default={})))
    rig_log = data.get("rig_log")
    if rig_log is not None:
        rig_log = P.path("", data, "rig_log")
    m = Manifest(name or "", rig, takes, cal, artifacts, rig_log, source or {}, created or "", version)
    return m, P.problems


def _check_rig(P: _Parser, rig: Rig) -> None:
    if not rig.cameras:
        P.bad("rig.cameras", "the rig has no cameras")
    seen_id: dict[str, int] = {}
    seen_num: dict[int, int] = {}
    by_pair: dict[int, list[tuple[int, Camera]]] = {}
    for i, c in enumerate(rig.cameras):
        if c.id in seen_id:
            P.bad(f"rig.cameras[{i}].id", f"duplicate camera id {c.id!r} (also rig.cameras[{seen_id[c.id]}])")
        seen_id.setdefault(c.id, i)
        if c.number in seen_num:
            P.bad(f"rig.cameras[{i}].number", f"duplicate camera number {c.number}")
        seen_num.setdefault(c.number, i)
        by_pair.setdefault(c.pair, []).append((i, c))
    for pair, members in sorted(by_pair.items()):
        sides = sorted(c.side for _, c in members)
        ids = [c.id for _, c in members]
        if len(members) == 1:
            i, c = members[0]
            P.bad(f"rig.cameras[{i}]", f"camera {c.id!r} has no pair: stereo pair {pair} needs a left "
                  f"and a right camera")
        elif sides != ["left", "right"]:
            P.bad("rig.cameras", f"stereo pair {pair} must be one left and one right camera, got "
                  f"{list(zip(ids, [c.side for _, c in members]))}")


# -- files ---------------------------------------------------------------------------------------
def manifest_path(path: str | Path) -> Path:
    """A session folder → its ``session.json``; a file path is returned as is."""
    p = Path(path)
    return p / MANIFEST_NAME if p.is_dir() or not p.suffix else p


def _check_files(root: Path, m: Manifest) -> list[str]:
    problems = []
    for where, rel in m.paths():
        if not rel:
            continue
        try:
            full = resolve_inside(root, rel)
        except SessionPathError as exc:
            problems.append(f"{where}: {exc}")
            continue
        if not full.exists():
            problems.append(f"{where}: missing file {rel!r}")
        elif full.is_dir() and not where.startswith("artifacts"):
            problems.append(f"{where}: {rel!r} is a folder, expected a file")
        elif not os.access(full, os.R_OK):
            problems.append(f"{where}: unreadable file {rel!r} (permission denied)")
        elif full.is_file():
            try:
                with open(full, "rb") as fh:
                    fh.read(1)
            except OSError as exc:
                problems.append(f"{where}: unreadable file {rel!r} ({exc.strerror or exc})")
    return problems


def non_finite(data: Any, where: str = "") -> list[tuple[str, str]]:
    """(location, "NaN" / "Infinity" / "-Infinity") of every non-finite float in a JSON tree.

    Iterative (a deep tree must not overflow the interpreter's recursion limit)."""
    out: list[tuple[str, str]] = []
    stack: list[tuple[str, Any]] = [(where, data)]
    while stack:
        w, v = stack.pop()
        if isinstance(v, float) and v != v:
            out.append((w or "(top level)", "NaN"))
        elif isinstance(v, float) and v in (float("inf"), float("-inf")):
            out.append((w or "(top level)", "Infinity" if v > 0 else "-Infinity"))
        elif isinstance(v, dict):
            stack.extend((f"{w}.{k}" if w else str(k), x) for k, x in reversed(list(v.items())))
        elif isinstance(v, (list, tuple)):
            stack.extend((f"{w}[{i}]", x) for i, x in reversed(list(enumerate(v))))
    return out


def load_manifest(path: str | Path, *, check_files: bool = True) -> tuple[Manifest, Path]:
    """Read and validate a session manifest; returns ``(manifest, session folder)``.

    Raises :class:`SessionError` with every problem found (the manifest is never partially used).
    """
    mpath = manifest_path(path)
    source = str(mpath)
    try:
        text = mpath.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SessionError(source, ["no session manifest here (session.json not found)"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SessionError(source, [f"cannot read the manifest: {exc}"]) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise SessionError(source, [f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}"]) from None
    except RecursionError:   # the C decoder recurses per level: a 200k-deep file overflows it
        raise SessionError(source, ["not a session manifest: nested too deeply to be read "
                                    "(a manifest is a few levels deep)"]) from None
    # Python's json reads NaN and ±Infinity, which JSON does not have: a manifest holding one was
    # not written by the studio, and a NaN time or size would poison everything computed from it
    problems = [f"{where}: {value} is not a number JSON allows; write a number (or null where "
                "the field is optional)" for where, value in non_finite(data)]
    if problems:
        raise SessionError(source, problems)
    manifest, problems = _parse(data)
    root = mpath.parent
    if manifest is not None and check_files:
        problems += _check_files(root, manifest)
    if problems:
        raise SessionError(source, problems)
    assert manifest is not None
    return manifest, root


def save_manifest(folder: str | Path, manifest: Manifest) -> Path:
    """Validate and atomically write ``manifest`` as ``<folder>/session.json``.

    The manifest is checked (structure, pairs, path form) before anything is written; files it
    names are not required to exist yet.
    """
    data = manifest.to_dict()
    # never written: NaN and ±Infinity are not JSON (another reader would refuse the file)
    problems = [f"{where}: {value} cannot be written (not a number JSON allows)"
                for where, value in non_finite(data)]
    if problems:
        raise SessionError(str(manifest_path(folder)), problems)
    _, problems = _parse(data)
    target = manifest_path(folder)
    if problems:
        raise SessionError(str(target), problems)
    return write_json_atomic(target, data)
