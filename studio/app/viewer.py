"""The stereo/mesh viewer's rules, Qt-free: which flashes there are, what each colour mode shows,
where the camera presets look, and what a picked point is.

:class:`ViewerModel` holds a session's reconstructed takes (from the manifest's flash artifacts,
:mod:`studio.reconstruct.artifacts`), its cameras (the geometric calibration), the current take,
flash and colour mode, and a few prepared flashes. :meth:`ViewerModel.prepare` is an engine step
(worker thread): it reads a flash's mesh and clouds (PLY), makes the display mesh within a
triangle budget (:func:`studio.reconstruct.display.display_mesh`) and every colour mode's values,
so the GUI thread only hands finished arrays to VTK. The panel (``studio.gui.viewer``) binds to
this model and draws; ``studio reconstruct`` writes what it reads.

Colour modes (:data:`MODES`): ``clear`` / ``filtered`` — the clear or the filtered camera's linear
RGB shown through the sRGB curve with one auto exposure per flash (both cameras' colours share
it, so the filter's darkening stays visible); ``confidence`` (0–1); ``pair`` (which pair's cloud a
vertex comes from: the most of its 16 nearest cloud points); ``curvature`` (mean curvature, 1/mm);
``error`` — on virtual sessions, the signed distance to the true surface in mm (+ behind it:
:class:`studio.reconstruct.evaluate.TruthErrors`, which the GUI passes in: this layer never reads
the virtual rig).

Signals (psygnal) fire on the thread that called the method (the GUI thread for the panel).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from psygnal import Signal

from studio.reconstruct.artifacts import flash_artifacts

__all__ = ["ColourMode", "MODES", "FlashScene", "CameraView", "PickInfo", "ViewerModel", "DisplayBudget",
           "DISPLAY_TRIANGLES", "DISPLAY_POINTS"]

#: display budgets: a mesh above this many triangles is simplified for display, a pair's cloud
#: subsampled to this many points. Software OpenGL (llvmpipe, Xvfb) spent 17 ms of GUI-thread CPU
#: per render of 154k triangles, 26–43 ms when the colours or the flash changed (VBOs rebuilt),
#: and 2–4× that on this shared machine under load (≈ 60–70 ms for 100k triangles at load 9):
#: 60k triangles still reached 55–60 ms now and then; 40k (a vertex every ≈ 1.5 mm on a face)
#: keep a change under 50 ms. The full mesh stays what picking reads and the files hold; a
#: machine with a GPU can raise this (``ViewerModel.prepare(max_triangles=...)``).
DISPLAY_TRIANGLES = 40_000
DISPLAY_POINTS = 15_000


class DisplayBudget:
    """How many triangles the display mesh may have, from what rendering costs here.

    The view reports each render's GUI-thread CPU time and the triangles it drew; the budget
    follows the measured cost per triangle so that a render takes about ``target_s`` (a fraction
    of the 50 ms a GUI-thread stall may last): a fast machine (a GPU) shows more of the mesh, a
    loaded one with software OpenGL less. Over the last 9 renders, the 90th percentile of the cost
    (a render that spikes — a loaded machine — lowers the budget at once; it recovers when renders
    are cheap again), within [``low``, ``high``]; the next flash prepared uses it.
    """

    def __init__(self, start: int = DISPLAY_TRIANGLES, target_s: float = 0.015, low: int = 10_000,
                 high: int = 300_000):
        self.triangles = int(start)
        self.target_s, self.low, self.high = float(target_s), int(low), int(high)
        self._costs: list[float] = []

    def rendered(self, cpu_s: float, triangles: int) -> int:
        """Record a render (GUI-thread CPU seconds, triangles drawn); the budget now."""
        if triangles >= 1000 and cpu_s > 0:
            self._costs = (self._costs + [cpu_s / triangles])[-9:]
            per = float(np.percentile(self._costs, 90))
            want = self.target_s / per
            self.triangles = int(min(max(want, self.low), self.high) // 1000 * 1000)
        return self.triangles


@dataclass(frozen=True)
class ColourMode:
    key: str
    label: str
    kind: str          # "rgb" (uint8 colours), "scalar" (a colour map and a bar) or "category"
    unit: str = ""
    cmap: str = ""
    symmetric: bool = False   # a range centred on zero


MODES: dict[str, ColourMode] = {m.key: m for m in (
    ColourMode("clear", "Clear camera colour", "rgb"),
    ColourMode("filtered", "Filtered camera colour", "rgb"),
    ColourMode("confidence", "Confidence", "scalar", "0–1", "viridis"),
    ColourMode("pair", "Pair", "category", "", "Set1"),
    ColourMode("curvature", "Mean curvature", "scalar", "1/mm", "coolwarm", True),
    ColourMode("error", "Error to truth (+ behind)", "scalar", "mm", "RdBu_r", True),
)}


def mode(key: str) -> ColourMode:
    try:
        return MODES[key]
    except KeyError:
        raise ValueError(f"unknown colour mode {key!r}; modes: {', '.join(MODES)}") from None


@dataclass
class CameraView:
    """A viewpoint: ``position``, ``focal_point`` (rig mm), ``up`` (unit), ``view_angle`` (degrees,
    vertical)."""

    name: str
    position: np.ndarray
    focal_point: np.ndarray
    up: np.ndarray
    view_angle: float


@dataclass
class PickInfo:
    """A picked vertex of the full mesh: its index, position (rig mm), six primaries (clear RGB,
    filtered RGB, camera-linear), confidence, the pairs and cameras that saw it (a cloud point of
    the pair within the support radius), its error to truth (mm, None without truth) and its
    distance (mm) from the picked point."""

    vertex: int
    position: np.ndarray
    six: np.ndarray
    confidence: float
    pairs: list[int]
    cameras: list[str]
    error_mm: float | None
    distance_mm: float

    def lines(self) -> list[str]:
        """The pick as text lines (the panel's info box, the CLI)."""
        c, f = self.six[:3], self.six[3:]
        out = [f"vertex {self.vertex} at ({self.position[0]:.1f}, {self.position[1]:.1f}, {self.position[2]:.1f}) mm",
               f"clear RGB     {c[0]:.4f}  {c[1]:.4f}  {c[2]:.4f}",
               f"filtered RGB  {f[0]:.4f}  {f[1]:.4f}  {f[2]:.4f}",
               f"confidence {self.confidence:.2f}",
               "seen by " + (", ".join(f"pair {k}" for k in self.pairs) + f" ({', '.join(self.cameras)})"
                             if self.pairs else "no pair within the support radius")]
        if self.error_mm is not None:
            out.append(f"error to truth {self.error_mm:+.3f} mm" if np.isfinite(self.error_mm)
                       else "error to truth: no true surface near")
        return out


@dataclass
class FlashScene:
    """One flash prepared for display (built by :meth:`ViewerModel.prepare` on a worker).

    ``mesh`` the full :class:`~studio.reconstruct.mesh.FlashMesh`; ``display`` its
    :class:`~studio.reconstruct.display.DisplayMesh`; ``mesh_values`` mode → per display vertex
    values (uint8 (M, 3) colours, or float32 (M,)); ``clouds`` pair → (points (P, 3), mode →
    values) subsampled for display; ``ranges`` mode → (lo, hi) of its colour map; ``errors`` the
    full mesh's per-vertex error (None without truth); ``seconds`` what preparing took.
    """

    take: str
    flash: int
    mesh: object
    display: object
    mesh_values: dict
    clouds: dict
    ranges: dict
    errors: np.ndarray | None
    vertex_pairs: np.ndarray           # (N,) uint8 bit k-1 set: pair k has a cloud point near the vertex
    support_mm: float
    seconds: float
    polys: dict = field(default_factory=dict)   # VTK data made on the worker ("mesh", pair → cloud)
    budget: int = 0                             # the display budget it was prepared with (triangles)
    bounds: tuple | None = None                 # (lo (3,), hi (3,)) rig mm of the mesh
    _tree: object = None

    def nearest_vertex(self, point: np.ndarray) -> tuple[int, float]:
        """Index and distance (mm) of the full mesh's vertex nearest ``point``."""
        d, i = self._tree.query(np.asarray(point, float).reshape(3))
        return int(i), float(d)


class ViewerModel:
    """The viewer's state and rules (module docstring)."""

    takes_changed = Signal(list)
    flash_changed = Signal(str, int)     # take, flash
    mode_changed = Signal(str)

    def __init__(self, cache: int = 6):
        self.session = None
        self.cameras: dict = {}
        self.camera_problems: list[str] = []
        self.truth = None                 # a TruthErrors-like callable, set by the GUI on virtual sessions
        self._flashes: dict[str, dict[int, dict[str, str]]] = {}
        self.take: str | None = None
        self.flash: int | None = None
        self.mode = "clear"
        self._cache: OrderedDict[tuple[str, int], FlashScene] = OrderedDict()
        self._cache_size = int(cache)
        self._lock = threading.Lock()
        self.budget = DisplayBudget()

    # -- the session -------------------------------------------------------------------------
    @staticmethod
    def read_session(session) -> tuple[dict, dict, list[str]]:
        """(flash artifacts take → flash → paths, cameras id → reconstruction Camera, problems)
        of a session: file I/O, any thread but the GUI's."""
        from studio.calibration.geometric import GeometryStoreError, load_rig_geometry
        from studio.reconstruct.sources import camera_from_geometry

        flashes = flash_artifacts(session.manifest)
        cams, problems = {}, []
        try:
            geo = load_rig_geometry(session, require_all=False)
        except GeometryStoreError as exc:
            geo, problems = {}, [str(exc)]
        for c in session.manifest.rig.cameras:
            if c.id in geo:
                try:
                    cams[c.id] = camera_from_geometry(geo[c.id], c)
                except ValueError as exc:
                    problems.append(str(exc))
        return flashes, cams, problems

    def set_session(self, session, flashes: dict, cameras: dict, problems: list[str] | None = None) -> None:
        """Show ``session`` with what :meth:`read_session` read (``takes_changed``)."""
        self.session = session
        self._flashes = flashes
        self.cameras = cameras
        self.camera_problems = list(problems or [])
        with self._lock:
            self._cache.clear()
        self.take = next(iter(flashes), None)
        self.flash = next(iter(flashes[self.take]), None) if self.take else None
        self.takes_changed.emit(self.takes())

    def takes(self) -> list[str]:
        return list(self._flashes)

    def shows(self, manifest) -> bool:
        """Whether the flashes shown are those ``manifest`` records (False: read it again)."""
        return flash_artifacts(manifest) == self._flashes

    def flashes(self, take: str | None = None) -> list[int]:
        take = take or self.take
        return list(self._flashes.get(take, {})) if take else []

    def files(self, take: str, flash: int) -> tuple[Path, Path | None]:
        """Absolute paths of a flash's mesh and cloud (None when no cloud was recorded)."""
        entry = self._flashes[take][flash]
        return self.session.path(entry["mesh"]), (self.session.path(entry["cloud"]) if "cloud" in entry else None)

    # -- the current flash and mode --------------------------------------------------------------
    def set_take(self, take: str) -> None:
        if take not in self._flashes:
            raise ValueError(f"take {take!r} has no reconstruction (takes with meshes: {', '.join(self._flashes) or 'none'};"
                             f" run: studio reconstruct SESSION --take {take})")
        self.take = take
        self.set_flash(self.flashes(take)[0])

    def set_flash(self, flash: int) -> None:
        if flash not in self._flashes.get(self.take, {}):
            raise ValueError(f"take {self.take!r} has no mesh of flash {flash}")
        self.flash = int(flash)
        self.flash_changed.emit(self.take, self.flash)

    def step(self, delta: int = 1, wrap: bool = True) -> int | None:
        """The flash ``delta`` places after the current one in the take (playback: wraps at the end)."""
        fl = self.flashes()
        if not fl or self.flash is None:
            return None
        i = fl.index(self.flash) + delta
        i = i % len(fl) if wrap else min(max(i, 0), len(fl) - 1)
        return fl[i]

    def set_mode(self, key: str) -> None:
        m = mode(key)
        if m.key == "error" and self.truth is None:
            raise ValueError("error to truth needs a virtual session's ground truth (a studio synth folder)")
        self.mode = m.key
        self.mode_changed.emit(m.key)

    def available_modes(self) -> list[ColourMode]:
        return [m for m in MODES.values() if m.key != "error" or self.truth is not None]

    def cached(self, take: str, flash: int) -> FlashScene | None:
        with self._lock:
            scene = self._cache.get((take, flash))
            if scene is not None:
                self._cache.move_to_end((take, flash))
            return scene

    # -- preparing a flash (worker thread) ----------------------------------------------------------
    def prepare(self, ctx, take: str, flash: int, max_triangles: int | None = None,
                max_points: int = DISPLAY_POINTS) -> FlashScene:
        """Engine step: a flash ready to draw (module docstring); kept in the model's cache.
        ``max_triangles`` default: :attr:`budget` (what rendering costs here)."""
        max_triangles = self.budget.triangles if max_triangles is None else int(max_triangles)
        from scipy.spatial import cKDTree

        from studio.reconstruct.display import display_mesh, display_rgb8, exposure_scale, mean_curvature
        from studio.reconstruct.ply import read_cloud_ply, read_flash_ply

        hit = self.cached(take, flash)
        if hit is not None:
            return hit
        t0 = time.perf_counter()
        progress = (lambda f, m: ctx.progress(f, m)) if ctx is not None else (lambda f, m: None)
        mesh_path, cloud_file = self.files(take, flash)
        # two progress events only: each one repaints the activity panel, and with an OpenGL view
        # in the window every repaint re-composes the window (software OpenGL: tens of ms)
        progress(0.05, f"{take} flash {flash}: preparing")
        mesh = read_flash_ply(mesh_path)
        cloud = read_cloud_ply(cloud_file)[0] if cloud_file is not None and cloud_file.exists() else None
        disp = display_mesh(mesh, max_triangles)
        src = disp.source
        support_mm = 1.5 * float(mesh.meta.get("voxel_mm", 1.0))
        # which pairs saw each vertex: a cloud point of the pair within the support radius
        vertex_pairs = np.zeros(mesh.n_vertices, np.uint8)
        nearest_pair = np.zeros(mesh.n_vertices, np.int16)
        clouds = {}
        rng = np.random.default_rng(int(flash))
        if cloud is not None and len(cloud):
            _, i = cKDTree(cloud.points).query(mesh.vertices, k=min(16, len(cloud)), workers=-1)
            near = cloud.pair[np.asarray(i).reshape(mesh.n_vertices, -1)]
            votes = np.stack([(near == k).sum(1) for k in range(1, 9)], axis=1)
            nearest_pair = (votes.argmax(1) + 1).astype(np.int16)
            for k in np.unique(cloud.pair):
                sel = np.flatnonzero(cloud.pair == k)
                dk, _ = cKDTree(cloud.points[sel]).query(mesh.vertices, distance_upper_bound=support_mm, workers=-1)
                vertex_pairs |= (np.isfinite(dk).astype(np.uint8) << np.uint8(int(k) - 1))
                if len(sel) > max_points:
                    sel = np.sort(rng.choice(sel, max_points, replace=False))
                clouds[int(k)] = sel
        gain = exposure_scale(mesh.clear)
        errors = None
        if self.truth is not None and getattr(self.truth, "has", lambda t, f: True)(take, flash):
            errors = self.truth(take, flash, mesh.vertices)
        curvature = mean_curvature(disp.vertices, disp.faces)
        values = {"clear": display_rgb8(mesh.clear[src], gain), "filtered": display_rgb8(mesh.filtered[src], gain),
                  "confidence": mesh.confidence[src].astype(np.float32),
                  "pair": nearest_pair[src].astype(np.float32), "curvature": curvature}
        if errors is not None:
            values["error"] = errors[src]
        ranges = {"confidence": (0.0, 1.0), "pair": (1.0, 4.0),
                  "curvature": _symmetric(curvature, 90, floor=1e-3)}
        if errors is not None:
            ranges["error"] = _symmetric(errors, 90, floor=0.1, ceiling=3.0)
        cloud_values = {}
        if cloud is not None:
            cloud_err = self.truth(take, flash, cloud.points) if errors is not None else None
            for k, sel in clouds.items():
                vals = {"clear": display_rgb8(cloud.clear[sel], gain), "filtered": display_rgb8(cloud.filtered[sel], gain),
                        "confidence": cloud.confidence[sel], "pair": cloud.pair[sel].astype(np.float32),
                        "curvature": np.zeros(len(sel), np.float32)}
                if cloud_err is not None:
                    vals["error"] = cloud_err[sel]
                cloud_values[k] = (cloud.points[sel], vals)
        scene = FlashScene(take, flash, mesh, disp, values, cloud_values, ranges, errors, vertex_pairs, support_mm,
                           0.0, _tree=cKDTree(mesh.vertices))
        scene.polys = _polys(scene)
        scene.budget = max_triangles
        if mesh.n_vertices:   # for the presets, on the GUI thread: not 250k vertices scanned there
            v = mesh.vertices.astype(np.float64)
            scene.bounds = (v.min(0), v.max(0))
        scene.seconds = time.perf_counter() - t0
        with self._lock:
            self._cache[(take, flash)] = scene
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        progress(1.0, f"{take} flash {flash}: ready ({mesh.n_faces:,} triangles, {scene.seconds:.1f} s)")
        return scene

    # -- what the panel asks ---------------------------------------------------------------------
    def values(self, scene: FlashScene, key: str | None = None) -> tuple[np.ndarray | None, ColourMode, tuple | None]:
        """The display mesh's values of a colour mode, the mode, and its range (None for RGB)."""
        m = mode(key or self.mode)
        return scene.mesh_values.get(m.key), m, scene.ranges.get(m.key)

    def pick(self, scene: FlashScene, point: np.ndarray, tolerance_mm: float | None = None) -> PickInfo | None:
        """What is at a picked rig point: the nearest full-mesh vertex, if within ``tolerance_mm``
        (default: 3 support radii); None otherwise (the click missed the mesh)."""
        i, d = scene.nearest_vertex(point)
        tol = 3 * scene.support_mm if tolerance_mm is None else tolerance_mm
        if d > tol:
            return None
        m = scene.mesh
        bits = int(scene.vertex_pairs[i])
        pairs = [k for k in range(1, 9) if bits & (1 << (k - 1))]
        cams = [c.id for c in sorted(self.cameras.values(), key=lambda c: (c.pair, c.side)) if c.pair in pairs]
        err = None if scene.errors is None else float(scene.errors[i])
        return PickInfo(i, m.vertices[i].astype(float), m.six()[i].astype(float), float(m.confidence[i]), pairs, cams,
                        err, d)

    def frustums(self, depth_mm: float | None = None) -> dict[str, np.ndarray]:
        """Camera id → (5, 3) viewing pyramid (:func:`studio.reconstruct.display.frustum_points`),
        ``depth_mm`` default a fifth of the distance to where the rig looks."""
        from studio.reconstruct.display import frustum_points

        if not self.cameras:
            return {}
        centre = self.centre()
        out = {}
        for cid, cam in self.cameras.items():
            d = depth_mm or 0.2 * float(np.linalg.norm(cam.centre - centre))
            out[cid] = frustum_points(cam, d)
        return out

    def centre(self) -> np.ndarray:
        """Where the rig looks (rig mm): the point nearest every optical axis."""
        from studio.reconstruct.rectify import working_centre

        cams = list(self.cameras.values())
        return working_centre(cams) if len(cams) >= 2 else np.zeros(3)

    def presets(self, scene: FlashScene | None = None) -> dict[str, CameraView]:
        """Viewpoints. ``front``: from the rig's mean camera direction toward the subject (the
        scene's mesh, else where the rig looks), far enough that the mesh fills the view; ``rig``:
        from behind and above the cameras, every frustum and the subject in view; ``pair k``: from
        between the pair's two cameras along the clear camera's axis, with its field of view
        (what the pair saw). Up is the cameras' −y (image up)."""
        if not self.cameras:
            return {}
        cams = list(self.cameras.values())
        centre, radius = self.centre(), 150.0
        if scene is not None and scene.bounds is not None:
            lo, hi = scene.bounds
            centre = 0.5 * (lo + hi)
            radius = 0.5 * float(np.linalg.norm(hi - lo))
        up = -np.mean([c.R[1] for c in cams], axis=0)
        up /= np.linalg.norm(up)
        eye = np.mean([c.centre for c in cams], axis=0)
        look = (centre - eye) / np.linalg.norm(centre - eye)
        fov = float(np.degrees(2 * np.arctan(0.5 * cams[0].height / cams[0].K[1, 1])))
        front = 30.0
        dist = radius / np.sin(np.radians(front / 2)) * 1.05
        out = {"front": CameraView("front", centre - look * dist, centre, _orthogonal(up, look), front)}
        # the rig: every camera and the subject inside one sphere, seen from behind the cameras and
        # 25° above their mean direction
        pts = np.vstack([[c.centre for c in cams], [centre]])
        mid = 0.5 * (pts.min(0) + pts.max(0))
        r = float(np.max(np.linalg.norm(pts - mid, axis=1))) + radius
        tilt = np.radians(25.0)
        direction = np.cos(tilt) * look - np.sin(tilt) * up
        rig_up = np.cos(tilt) * up + np.sin(tilt) * look
        out["rig"] = CameraView("rig", mid - direction * r / np.sin(np.radians(20.0)), mid,
                                _orthogonal(rig_up, direction), 40.0)
        for k in sorted({c.pair for c in cams}):
            pc = [c for c in cams if c.pair == k]
            left = next((c for c in pc if c.side == "left"), pc[0])
            pos = np.mean([c.centre for c in pc], axis=0)
            d = float(np.linalg.norm(centre - pos))
            fv = float(np.degrees(2 * np.arctan(0.5 * left.height / left.K[1, 1])))
            out[f"pair {k}"] = CameraView(f"pair {k}", pos, pos + left.view_direction() * d, -left.R[1], fv)
        return out

    @staticmethod
    def save_image(ctx, image: np.ndarray, path: str | Path) -> Path:
        """Engine step: write a screenshot (H, W, 3|4) uint8 RGB(A) as PNG, atomically."""
        import cv2

        from studio.session.atomic import atomic_path

        path = Path(path)
        img = np.asarray(image, np.uint8)
        bgr = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA if img.shape[-1] == 4 else cv2.COLOR_RGB2BGR)
        with atomic_path(path, suffix=".png") as tmp:
            if not cv2.imwrite(str(tmp), bgr):
                raise OSError(f"{path}: the image could not be written")
        return path


def _orthogonal(up: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``up`` made a unit vector perpendicular to ``direction`` (a camera's view-up)."""
    d = direction / np.linalg.norm(direction)
    u = up - (up @ d) * d
    return u / np.linalg.norm(u)


def _symmetric(a: np.ndarray, pct: float, floor: float, ceiling: float = np.inf) -> tuple[float, float]:
    """A range ±(the ``pct`` percentile of |a|), within [``floor``, ``ceiling``], for a
    diverging colour map (rounded to two significant digits: a bar an artist can read)."""
    a = np.asarray(a, np.float64)
    a = np.abs(a[np.isfinite(a)])
    r = min(max(float(np.percentile(a, pct)) if a.size else floor, floor), ceiling)
    r = float(f"{r:.2g}")
    return (-r, r)


def _polys(scene: FlashScene) -> dict:
    """VTK data of a scene (pyvista PolyData with every mode's array), made on the worker so the
    GUI thread only attaches it to actors."""
    import pyvista as pv

    d = scene.display
    f = d.faces
    mesh = pv.PolyData(d.vertices, np.c_[np.full(len(f), 3, np.int32), f].ravel() if len(f) else None)
    mesh.point_data["Normals"] = d.normals
    mesh.point_data.active_normals_name = "Normals"
    for key, vals in scene.mesh_values.items():
        mesh.point_data[key] = vals
    out = {"mesh": mesh}
    for k, (pts, vals) in scene.clouds.items():
        cloud = pv.PolyData(np.asarray(pts, np.float32))
        for key, v in vals.items():
            cloud.point_data[key] = v
        out[k] = cloud
    return out
