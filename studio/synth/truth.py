"""The ground truth of a synthetic session: everything the virtual rig knows and a real shoot
never tells. It lives in its own folder next to the session (``<out>/truth`` beside
``<out>/session``) and is never read by the pipeline — only by tests and benchmarks that measure
the pipeline against it.

Layout::

    truth.json                       format "studio.synth-truth/1": preset, seed, rig (cameras with
                                     K, dist, R, t, spectral response, gains, white balance, tone
                                     curve, noise, frame period, readout, latency; LED panels),
                                     clocks, and per recording: kind, rig-log timing, flash times,
                                     each camera's shutter timeline (frame start times = time
                                     offsets), per-flash board poses, hemoglobin weights
    subject/maps.exr                 melanin, hemoglobin (neutral), specular, detail (UV, float32)
    subject/regions.exr              the face layout's region masks
    subject/mesh.ply                 the neutral mesh with UVs (mm)
    takes/<take>/vertices.npy        (flashes, vertices, 3) float32 mm: the mesh at every flash
    takes/<take>/hemoglobin.exr      strain and emotion bases of the take's hemoglobin model
    takes/<take>/depth/<cam>/flash-NNNN.exr   per flash, per camera depth (mm along the optical
                                     axis, 0 where not the subject; PXR24-compressed float)
    takes/<take>/reference/<cam>.exr one flash (``reference_flash``) in full: the global-shutter
                                     linear image R, G, B (camera-linear, gains applied, no
                                     noise), and wd, ws, u, v, depth per pixel
    takes/<take>/reference/<cam>-prev.exr, <cam>-next.exr   R, G, B of the flashes before/after

Times are rig seconds (see :mod:`studio.synth.rig_script`); host wall clock = ``epoch`` + rig time.
Arrays are read with ``allow_pickle=False``; nothing is ever unpickled.
"""

from __future__ import annotations

import json
import queue
import shutil
import threading
from pathlib import Path

import numpy as np

from studio.session.atomic import atomic_path, write_json_atomic
from studio.session.exr import read_exr, write_exr
from studio.synth.cameras import LedPanel, VirtualCamera
from studio.synth.face_mesh import FaceMesh
from studio.synth.mesh_io import read_ply, write_ply
from studio.synth.strobe import ShutterTimeline

__all__ = ["TRUTH_FORMAT", "TruthWriter", "GroundTruth", "truth_folder"]

TRUTH_FORMAT = "studio.synth-truth/1"


def truth_folder(out: str | Path) -> Path:
    return Path(out) / "truth"


class NpyStream:
    """Write a (n, *shape) float32 ``.npy`` one (*shape) slice at a time (memory: one slice).

    Slices go to a raw side file; :meth:`close` writes the real ``.npy`` (header + data) and
    removes it. Nothing is held in memory, so takes of any length stream.
    """

    def __init__(self, path: Path, shape: tuple[int, ...]):
        self.path = Path(path)
        self.shape = tuple(int(x) for x in shape)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._raw = self.path.with_name(self.path.name + ".raw")
        self._fh = open(self._raw, "wb")
        self.count = 0

    def append(self, array: np.ndarray) -> None:
        a = np.ascontiguousarray(array, dtype="<f4")
        if a.shape != self.shape:
            raise ValueError(f"{self.path.name}: slice must be {self.shape}, got {a.shape}")
        self._fh.write(a.tobytes())
        self.count += 1

    def close(self) -> None:
        self._fh.close()
        header = {"descr": "<f4", "fortran_order": False, "shape": (self.count, *self.shape)}
        with atomic_path(self.path, durable=False) as tmp:
            with open(tmp, "wb") as out, open(self._raw, "rb") as src:
                np.lib.format.write_array_header_2_0(out, header)
                shutil.copyfileobj(src, out, 16 << 20)
        self._raw.unlink()


class TruthWriter:
    """Writes a ground-truth folder (files as they are produced; ``truth.json`` last).

    Per-flash depth maps are written by one background thread (a bounded queue, so rendering
    never runs far ahead); :meth:`close` waits for it and re-raises any write error.
    """

    def __init__(self, root: str | Path, background: bool = True):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self._queue: queue.Queue | None = None
        self._error: BaseException | None = None
        if background:
            self._queue = queue.Queue(maxsize=8)
            self._thread = threading.Thread(target=self._work, name="truth-writer", daemon=True)
            self._thread.start()

    def _work(self) -> None:
        assert self._queue is not None
        while True:
            job = self._queue.get()
            if job is None:
                return
            if self._error is None:
                try:
                    job()
                except BaseException as exc:  # reported by close()
                    self._error = exc

    def _submit(self, job) -> None:
        if self._error is not None:
            raise self._error
        if self._queue is None:
            job()
        else:
            self._queue.put(job)

    def close(self) -> None:
        """Finish pending writes; raise the first error a background write met."""
        if self._queue is not None:
            self._queue.put(None)
            self._thread.join()
            self._queue = None
        if self._error is not None:
            raise self._error

    def subject(self, maps, mesh: FaceMesh) -> None:
        write_exr(self.root / "subject" / "maps.exr", maps.arrays())
        write_exr(self.root / "subject" / "regions.exr", maps.regions)
        write_ply(self.root / "subject" / "mesh.ply", mesh.vertices, mesh.faces, mesh.uv)

    def take_vertices(self, take: str, n_vertices: int) -> NpyStream:
        """A stream for the take's (flashes, vertices, 3) mesh positions, one flash at a time."""
        return NpyStream(self.root / "takes" / take / "vertices.npy", (int(n_vertices), 3))

    def take_hemoglobin(self, take: str, strain: np.ndarray, emotion: np.ndarray) -> None:
        write_exr(self.root / "takes" / take / "hemoglobin.exr", {"strain": strain, "emotion": emotion})

    def depth(self, take: str, cam: str, flash: int, depth: np.ndarray) -> None:
        # the truth folder is made visible as a whole at the end: no per-file fsync needed
        path = self.root / "takes" / take / "depth" / cam / f"flash-{flash:04d}.exr"
        self._submit(lambda: write_exr(path, {"Z": depth}, compression="pxr24", durable=False))

    def reference(self, take: str, cam: str, image) -> None:
        ch = {"R": image.linear[..., 0], "G": image.linear[..., 1], "B": image.linear[..., 2], "depth": image.depth}
        ch.update(image.aux or {})
        write_exr(self.root / "takes" / take / "reference" / f"{cam}.exr", ch)

    def neighbour(self, take: str, cam: str, which: str, image) -> None:
        """The flashes just before/after the reference flash (linear R, G, B only)."""
        ch = {"R": image.linear[..., 0], "G": image.linear[..., 1], "B": image.linear[..., 2]}
        write_exr(self.root / "takes" / take / "reference" / f"{cam}-{which}.exr", ch)

    def index(self, data: dict) -> None:
        self.close()
        write_json_atomic(self.root / "truth.json", {"format": TRUTH_FORMAT, **data})


class GroundTruth:
    """Read access to a ground-truth folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        path = self.root / "truth.json"
        if not path.is_file():
            raise FileNotFoundError(f"no ground truth at {self.root} (truth.json missing)")
        data = json.loads(path.read_text())
        if data.get("format") != TRUTH_FORMAT:
            raise ValueError(f"{path}: not a ground-truth index (expected {TRUTH_FORMAT!r})")
        self.data = data
        self.cameras = {c["id"]: VirtualCamera.from_dict(c) for c in data["rig"]["cameras"]}
        self.lights = [LedPanel.from_dict(d) for d in data["rig"]["lights"]]
        self.recordings: dict[str, dict] = data["recordings"]

    # -- rig and timing ------------------------------------------------------------------------
    def camera(self, cam_id: str) -> VirtualCamera:
        return self.cameras[cam_id]

    def pair(self, k: int) -> tuple[VirtualCamera, VirtualCamera]:
        cams = [c for c in self.cameras.values() if c.pair == k]
        return next(c for c in cams if c.side == "left"), next(c for c in cams if c.side == "right")

    def timeline(self, recording: str, cam_id: str) -> ShutterTimeline:
        return ShutterTimeline.from_dict(self.recordings[recording]["timelines"][cam_id])

    def flash_times(self, recording: str) -> np.ndarray:
        return np.asarray(self.recordings[recording]["flash_times"], dtype=np.float64)

    def flash_width(self, recording: str) -> float:
        return float(self.recordings[recording]["timing"]["width_s"])

    # -- subject ---------------------------------------------------------------------------------
    def maps(self) -> dict[str, np.ndarray]:
        return read_exr(self.root / "subject" / "maps.exr")

    def regions(self) -> dict[str, np.ndarray]:
        return read_exr(self.root / "subject" / "regions.exr")

    def mesh(self) -> FaceMesh:
        return read_ply(self.root / "subject" / "mesh.ply")

    def vertices(self, take: str) -> np.ndarray:
        """(flashes, N, 3) mesh vertices (mm) at every flash of the take."""
        return np.load(self.root / "takes" / take / "vertices.npy", allow_pickle=False)

    def hemoglobin(self, take: str, flash: int) -> np.ndarray:
        """The UV hemoglobin map at one flash of a take (the neutral map + weighted bases)."""
        h0 = self.maps()["hemoglobin"]
        bases = read_exr(self.root / "takes" / take / "hemoglobin.exr")
        g = self.recordings[take]["hemoglobin_weights"]["strain"][flash]
        e = self.recordings[take]["hemoglobin_weights"]["emotion"][flash]
        return np.maximum(h0 + g * bases["strain"] + e * bases["emotion"], 0.0005).astype(np.float32)

    def depth(self, take: str, cam_id: str, flash: int) -> np.ndarray:
        return read_exr(self.root / "takes" / take / "depth" / cam_id / f"flash-{flash:04d}.exr")["Z"]

    def reference_flash(self, take: str) -> int:
        return int(self.recordings[take]["reference_flash"])

    def reference(self, take: str, cam_id: str, which: str = "") -> dict[str, np.ndarray]:
        """The reference flash's channels; ``which`` "prev"/"next" for the flashes around it."""
        name = f"{cam_id}-{which}.exr" if which else f"{cam_id}.exr"
        return read_exr(self.root / "takes" / take / "reference" / name)

    def board_pose(self, recording: str, flash: int) -> tuple[np.ndarray, np.ndarray]:
        p = self.recordings[recording]["board_poses"][flash]
        return np.asarray(p["R"], float), np.asarray(p["t"], float)
