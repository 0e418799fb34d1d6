"""The inspector over time, Qt-free: a processed take's flashes, their maps, several ROIs and their
time curves, and a playback position — what the take inspector panel binds to.

A take is processed by ``studio perfcap`` (files: :mod:`studio.perfcap.artifacts`): every flash
has the two textures (``textures.exr``: R G B Rf Gf Bf, the contributing pair, validity) and its
chromophore maps in one UV atlas (S × S texels, row 0 at the top, v up), so a texel is the same
patch of skin in every flash and a region can be followed through the take.

**Time curves** (:meth:`TakeView.roi_curve`) use the consistent joint estimator
(:func:`studio.app.inspector.roi_time_curve` → :func:`studio.core.roi_estimate.solve_roi`): the
melanin of the region is solved once from *all* the reference take's flashes (neutral; one
melanin shared by their texels, thesis §5.8: melanin does not change over a session), held for
every flash of the take, one hemoglobin per flash with its covariance, and the relative change
against the neutral flashes' mean hemoglobin with its 1σ (delta method on the joint covariance
plus the model-mismatch floor, :data:`studio.core.roi_estimate.MISMATCH_FLOOR`). A region's
texels come through the pair that contributes most of them in the reference flash (the six
primaries of a texel are only meaningful through its own pair's calibrated model,
:func:`studio.calibration.pipeline.pair_model`); texels of other pairs are left out and counted.

Nothing here is slow on its own thread's terms, but all of it reads files or solves: the GUI
runs :meth:`load` and :meth:`roi_curve` on engine workers.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from psygnal import Signal

from studio.perfcap.artifacts import FOLDER, flash_dir, reference_path

__all__ = ["TEXTURE_VIEWS", "TakeView", "Roi", "Playback", "processed_takes"]

#: views that are textures rather than maps (from ``textures.exr``)
TEXTURE_VIEWS = ("clear", "filtered")


def processed_takes(session) -> list[str]:
    """Takes with a finished performance capture, in manifest order."""
    from studio.perfcap.export_take import exportable_takes

    return exportable_takes(session)


@dataclass(frozen=True)
class Roi:
    """A rectangle of atlas texels: ``rows`` and ``cols`` half-open ranges; ``name`` shown in the legend."""

    name: str
    rows: tuple[int, int]
    cols: tuple[int, int]

    def slices(self) -> tuple[slice, slice]:
        return slice(*self.rows), slice(*self.cols)


class TakeView:
    """One processed take of a session (module docstring). ``session`` a :class:`Session`."""

    def __init__(self, session, take: str):
        self.session = session
        self.take = take
        self.root = Path(session.root) / FOLDER
        path = self.root / take / "summary.json"
        if not path.is_file():
            raise ValueError(f"take {take!r} of {session.root} has no performance capture; "
                             f"run: studio perfcap {session.root} --take {take}")
        self.summary = json.loads(path.read_text())
        self.flashes: list[int] = [int(f) for f in self.summary["vertex_flashes"]]
        ref = self.summary["reference"]
        self.reference_take, self.reference_flash = ref["take"], int(ref["flash"])
        self.noise = float(self.summary.get("params", {}).get("noise", 0.01))
        self.fps = float(session.manifest.rig.frame_rate)
        self._models: dict[int, object] = {}
        self._lock = threading.Lock()
        self._vertices = None
        self._reference_mesh = None
        self._view_names: list[str] | None = None
        self._trees: dict = {}
        self._sampler = None
        self._neutral: list[int] | None = None

    # -- files -----------------------------------------------------------------------------
    def textures(self, flash: int, take: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``six`` (S, S, 6) float32 linear (NaN off the face) and ``contribution`` (S, S) int
        (the contributing pair, −1 none) of a flash (of ``take``, default this one)."""
        from studio.session.exr import read_exr

        ch = read_exr(flash_dir(self.root, take or self.take, flash) / "textures.exr")
        valid = ch["valid"] > 0.5
        six = np.stack([ch[c] for c in ("R", "G", "B", "Rf", "Gf", "Bf")], axis=-1)
        six[~valid] = np.nan
        return six, np.where(valid, np.round(ch["contribution"]).astype(np.int32), -1)

    def load(self, flash: int, view: str) -> np.ndarray:
        """A flash's ``view``: a map (S, S) float32 in its stored units (:data:`studio.core.images.MAP_UNITS`)
        or a texture (S, S, 3) linear RGB (``clear``, ``filtered``)."""
        if flash not in self.flashes:
            raise KeyError(f"take {self.take!r} has no flash {flash} (flashes {self.flashes[0]}–{self.flashes[-1]})")
        if view in TEXTURE_VIEWS:
            six, _ = self.textures(flash)
            return np.ascontiguousarray(six[..., :3] if view == "clear" else six[..., 3:])
        from studio.session.exr import read_exr

        path = flash_dir(self.root, self.take, flash) / "maps" / f"{view}.exr"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no {view} map for take {self.take!r} flash {flash}")
        return read_exr(path)["Y"]

    def views(self) -> list[str]:
        """What can be shown for this take: its maps (from the first flash's folder) and the
        textures (read once, then kept)."""
        if self._view_names is None:
            folder = flash_dir(self.root, self.take, self.flashes[0]) / "maps"
            maps = sorted(p.stem for p in folder.glob("*.exr"))
            first = [m for m in ("delta_hemoglobin", "relative_change", "hemoglobin", "melanin") if m in maps]
            self._view_names = first + [m for m in maps if m not in first] + list(TEXTURE_VIEWS)
        return list(self._view_names)

    def atlas_size(self) -> int:
        return int(self.summary.get("params", {}).get("atlas_size", 512))

    # -- mesh (for the viewer link) ----------------------------------------------------------
    def reference_mesh(self):
        from studio.perfcap.reference import load_reference

        if self._reference_mesh is None:
            self._reference_mesh = load_reference(reference_path(self.root))
        return self._reference_mesh

    def vertices(self, flash: int) -> np.ndarray:
        """(N, 3) rig mm of the tracked mesh at ``flash``."""
        if self._vertices is None:
            self._vertices = np.load(self.root / self.take / "vertices.npy", allow_pickle=False)
        return self._vertices[self.flashes.index(flash)]

    # -- the mesh ↔ map link ----------------------------------------------------------------
    def texel_at_point(self, flash: int, point) -> tuple[int, int, float]:
        """The atlas texel (row, col) under a rig point (mm) at ``flash`` — a vertex picked in the
        mesh viewer — and the distance (mm) from the point to the tracked vertex it was tied to:
        the nearest tracked vertex (scipy k-d tree), one of its UV corners (texel centre
        convention of :mod:`studio.perfcap.atlas`)."""
        from scipy.spatial import cKDTree

        key = ("tree", flash)
        with self._lock:
            tree = self._trees.get(key)
            if tree is None:
                tree = self._trees[key] = cKDTree(self.vertices(flash))
        d, v = tree.query(np.asarray(point, float).reshape(3))
        ref = self.reference_mesh()
        corner = int(np.flatnonzero(ref.uv_vertex == v)[0])
        u, w = (float(x) for x in ref.uv[corner])
        S = int(ref.atlas_size)
        return (int(np.clip(np.floor((1.0 - w) * S), 0, S - 1)), int(np.clip(np.floor(u * S), 0, S - 1)), float(d))

    def point_at_texel(self, flash: int, row: int, col: int) -> np.ndarray | None:
        """The rig point (3,) mm of texel (row, col) on the tracked mesh at ``flash`` (the atlas's
        triangle and barycentric weights, :func:`studio.perfcap.atlas.rasterize_atlas`, made once);
        None for a texel off the atlas's charts."""
        from studio.perfcap.atlas import rasterize_atlas

        with self._lock:
            if self._sampler is None:
                sampler = rasterize_atlas(self.reference_mesh())
                index = np.full((sampler.size, sampler.size), -1, np.int64)
                index[sampler.rows, sampler.cols] = np.arange(sampler.rows.size)
                self._sampler = (sampler, index)
        sampler, index = self._sampler
        k = int(index[row, col]) if 0 <= row < sampler.size and 0 <= col < sampler.size else -1
        if k < 0:
            return None
        v = self.vertices(flash)[sampler.faces[sampler.face[k]]]
        return np.asarray(sampler.bary[k] @ v, float)

    # -- ROI time curves ---------------------------------------------------------------------
    def model(self, pair: int):
        from studio.calibration.pipeline import pair_model

        with self._lock:
            if pair not in self._models:
                self._models[pair] = pair_model(self.session, pair, require_accepted=False)
            return self._models[pair]

    def neutral_flashes(self) -> list[int]:
        """The reference take's flashes (melanin comes from all of them; read once, then kept)."""
        if self._neutral is None:
            if self.reference_take == self.take:
                self._neutral = list(self.flashes)
            else:
                path = self.root / self.reference_take / "summary.json"
                if not path.is_file():
                    raise ValueError(f"the reference take {self.reference_take!r} has no performance capture; "
                                     f"run: studio perfcap {self.session.root} --take {self.reference_take}")
                self._neutral = [int(f) for f in json.loads(path.read_text())["vertex_flashes"]]
        return list(self._neutral)

    def roi_curve(self, roi: Roi, ctx=None) -> dict:
        """The ROI's hemoglobin over the take (module docstring). Returns ``flashes`` (F,),
        ``hemoglobin``/``hemoglobin_sigma`` (F,) volume fraction, ``relative_change``/
        ``relative_change_sigma`` (F,) fraction of the neutral mean, ``texels`` (F,), ``melanin``
        ± σ, ``pair`` and ``other_pair_texels`` (left out), ``neutral`` (the reference take's
        flashes used for the melanin and the baseline)."""
        from studio.app.inspector import roi_time_curve
        from studio.engine.progress import as_progress

        ctx = as_progress(ctx)
        rows, cols = roi.slices()
        own = [(self.take, f) for f in self.flashes]
        neutral = [(self.reference_take, f) for f in self.neutral_flashes()]
        frames = neutral + [x for x in own if x not in neutral]
        data, contrib = [], []
        for i, (take, f) in enumerate(frames):
            ctx.progress(0.8 * i / len(frames), f"{roi.name}: {take} flash {f}")
            six, c = self.textures(f, take)
            data.append(six[rows, cols])
            contrib.append(c[rows, cols])
        ref_index = frames.index((self.reference_take, self.reference_flash)) if (
            self.reference_take, self.reference_flash) in frames else 0
        pairs, counts = np.unique(contrib[ref_index][contrib[ref_index] >= 0], return_counts=True)
        if pairs.size == 0:
            raise ValueError(f"{roi.name}: no texel of the region is on the face in the reference flash")
        pair = int(pairs[np.argmax(counts)])
        other = 0
        for d, c in zip(data, contrib):
            off = (c != pair) & (c >= 0)
            other += int(off.sum())
            d[c != pair] = np.nan
        ctx.progress(0.85, f"{roi.name}: joint estimate over {len(frames)} flashes")
        full = (slice(None), slice(None))
        curve = roi_time_curve(data, self.model(pair), *full, neutral=range(len(neutral)), noise=self.noise)
        pick = [frames.index(x) for x in own]
        out = {k: np.asarray(curve[k])[pick] for k in ("hemoglobin", "hemoglobin_sigma", "relative_change",
                                                        "relative_change_sigma", "texels")}
        out |= {"flashes": np.array(self.flashes), "melanin": curve["melanin"], "melanin_sigma": curve["melanin_sigma"],
                "pair": pair, "other_pair_texels": other, "neutral": [f for _, f in neutral], "roi": roi,
                "take": self.take}
        ctx.progress(1.0, f"{roi.name}: done")
        return out


class Playback:
    """The timeline's position over a take's flashes: ``index`` into ``flashes``, stepping and
    looping for play. ``changed(index, flash)`` is emitted on the thread that moved it."""

    changed = Signal(int, int)

    def __init__(self, flashes: list[int] | None = None):
        self.flashes: list[int] = list(flashes or [])
        self.index = 0

    def set_flashes(self, flashes: list[int]) -> None:
        self.flashes = list(flashes)
        self.seek(min(self.index, max(len(self.flashes) - 1, 0)), force=True)

    @property
    def flash(self) -> int | None:
        return self.flashes[self.index] if self.flashes else None

    def seek(self, index: int, force: bool = False) -> None:
        if not self.flashes:
            return
        index = int(np.clip(index, 0, len(self.flashes) - 1))
        if index != self.index or force:
            self.index = index
            self.changed.emit(index, self.flashes[index])

    def step(self, by: int = 1) -> None:
        """Next (or previous) flash, wrapping at the ends (what play does on every tick)."""
        if self.flashes:
            self.seek((self.index + by) % len(self.flashes))
