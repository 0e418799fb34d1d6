"""The flash mesh on disk: binary little-endian PLY in rig millimetres with six-primary colour.

Per vertex: ``x y z`` (float, mm, rig frame), ``nx ny nz``, ``clear_r clear_g clear_b`` and
``filtered_r filtered_g filtered_b`` (float, camera-linear RGB of the clear and the filtered
camera — the six primaries), ``confidence`` (float, 0–1), ``support`` (uchar, pairs that saw
it). Faces: ``vertex_indices`` (uchar count, int indices). Header comments carry the provenance:
``studio-reconstruction 1``, ``take <name>``, ``flash <index>``, ``units mm``, ``frame <name>``
and one ``meta <key> <json>`` per extra entry. Any PLY reader opens it (Blender, MeshLab,
trimesh, VTK); the colour properties are ordinary float properties.

The pairs' dual-colour clouds of a flash go beside it (``write_cloud_ply``): the same header
comments (``studio-cloud 1``), per point ``x y z nx ny nz``, the six primaries, ``confidence``,
``pair`` (uchar) and ``u v`` (float, where the clear camera saw it, px), no faces.

Writes are atomic (temporary file, rename): a killed process leaves the previous file or none.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from studio.reconstruct.cloud import DualColourCloud
from studio.reconstruct.mesh import FlashMesh
from studio.session.atomic import atomic_path

__all__ = ["write_flash_ply", "read_flash_ply", "write_cloud_ply", "read_cloud_ply", "PLY_FORMAT",
           "CLOUD_FORMAT", "PlyError"]

PLY_FORMAT = "studio-reconstruction 1"
CLOUD_FORMAT = "studio-cloud 1"
_VERTEX = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
           ("clear_r", "<f4"), ("clear_g", "<f4"), ("clear_b", "<f4"),
           ("filtered_r", "<f4"), ("filtered_g", "<f4"), ("filtered_b", "<f4"),
           ("confidence", "<f4"), ("support", "u1")]
_CLOUD = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
          ("clear_r", "<f4"), ("clear_g", "<f4"), ("clear_b", "<f4"),
          ("filtered_r", "<f4"), ("filtered_g", "<f4"), ("filtered_b", "<f4"),
          ("confidence", "<f4"), ("pair", "u1"), ("u", "<f4"), ("v", "<f4")]
_PLY_NAME = {"<f4": "float", "u1": "uchar"}
_FACE = np.dtype([("n", "u1"), ("i", "<i4", (3,))])


class PlyError(ValueError):
    """A PLY file that is not a studio flash mesh (names the file and the problem)."""


def _write(path: str | Path, fmt: str, take: str, flash: int, meta: dict, frame: str, layout: list,
           columns: dict, faces: np.ndarray | None) -> Path:
    """One binary PLY: header comments, a vertex element of ``layout`` filled from ``columns``,
    an optional triangle element; written atomically."""
    n = len(next(iter(columns.values())))
    vert = np.zeros(n, dtype=layout)
    for name, col in columns.items():
        vert[name] = col
    comments = [fmt, f"take {take}", f"flash {int(flash)}", "units mm", f"frame {frame}"]
    comments += [f"meta {k} {json.dumps(v, separators=(',', ':'))}" for k, v in sorted(meta.items())]
    for c in comments:
        if "\n" in c or "\r" in c:
            raise ValueError(f"PLY comment with a line break: {c!r}")
    props = "".join(f"property {_PLY_NAME[t]} {name}\n" for name, t in layout)
    face_head = "" if faces is None else (f"element face {len(faces)}\n"
                                          "property list uchar int vertex_indices\n")
    header = ("ply\nformat binary_little_endian 1.0\n" + "".join(f"comment {c}\n" for c in comments)
              + f"element vertex {n}\n{props}{face_head}end_header\n").encode("utf-8")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(vert.tobytes())
            if faces is not None:
                rows = np.zeros(len(faces), dtype=_FACE)
                rows["n"] = 3
                rows["i"] = faces
                fh.write(rows.tobytes())
    return Path(path)


def _read(path: str | Path, fmt: str, layout: list, what: str, with_faces: bool):
    """(vertex records, faces (F, 3) int32 or None, take, flash, meta) of a file :func:`_write` made."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise PlyError(f"{path}: cannot be read ({exc})") from None
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise PlyError(f"{path}: not a PLY file")
    header = data[:end].decode("utf-8", "replace").splitlines()
    body = data[end + len(b"end_header\n"):]
    if "format binary_little_endian 1.0" not in header:
        raise PlyError(f"{path}: not binary little-endian")
    comments = [h[len("comment "):] for h in header if h.startswith("comment ")]
    if fmt not in comments:
        raise PlyError(f"{path}: not a {what} (no '{fmt}' comment)")
    take, flash, meta = "", -1, {}
    for c in comments:
        if c.startswith("take "):
            take = c[5:]
        elif c.startswith("flash "):
            flash = int(c[6:])
        elif c.startswith("meta "):
            _, key, value = c.split(" ", 2)
            meta[key] = json.loads(value)
    try:
        nv = int(next(h for h in header if h.startswith("element vertex")).split()[2])
        nf = int(next(h for h in header if h.startswith("element face")).split()[2]) if with_faces else 0
    except (StopIteration, IndexError, ValueError):
        raise PlyError(f"{path}: vertex/face counts missing") from None
    props = [h.split()[2] for h in header if h.startswith("property ") and not h.startswith("property list")]
    if props != [name for name, _ in layout]:
        raise PlyError(f"{path}: unexpected vertex properties {props}")
    vsize = np.dtype(layout).itemsize * nv
    if len(body) < vsize + _FACE.itemsize * nf:
        raise PlyError(f"{path}: truncated ({len(body)} bytes of {vsize + _FACE.itemsize * nf})")
    vert = np.frombuffer(body, dtype=layout, count=nv)
    if not with_faces:
        return vert, None, take, flash, meta
    faces = np.frombuffer(body, dtype=_FACE, count=nf, offset=vsize)
    if nf and (faces["n"] != 3).any():
        raise PlyError(f"{path}: faces must be triangles")
    idx = faces["i"].astype(np.int32)
    if nf and (idx.min() < 0 or idx.max() >= nv):
        raise PlyError(f"{path}: face indices outside the {nv} vertices")
    return vert, idx.reshape(-1, 3), take, flash, meta


def _cols(vert, *names) -> np.ndarray:
    return np.stack([vert[n] for n in names], axis=1).astype(np.float32)


def write_flash_ply(path: str | Path, mesh: FlashMesh, frame: str = "rig") -> Path:
    """Write ``mesh`` (see the module docstring); returns the path."""
    v, nrm, c, f = mesh.vertices, mesh.normals, mesh.clear, mesh.filtered
    columns = {"x": v[:, 0], "y": v[:, 1], "z": v[:, 2], "nx": nrm[:, 0], "ny": nrm[:, 1], "nz": nrm[:, 2],
               "clear_r": c[:, 0], "clear_g": c[:, 1], "clear_b": c[:, 2],
               "filtered_r": f[:, 0], "filtered_g": f[:, 1], "filtered_b": f[:, 2],
               "confidence": mesh.confidence, "support": mesh.support}
    return _write(path, PLY_FORMAT, mesh.take, mesh.flash, mesh.meta, frame, _VERTEX, columns,
                  np.asarray(mesh.faces, np.int32).reshape(-1, 3))


def read_flash_ply(path: str | Path) -> FlashMesh:
    """Read a file written by :func:`write_flash_ply` (validates the layout; raises :class:`PlyError`)."""
    vert, faces, take, flash, meta = _read(path, PLY_FORMAT, _VERTEX, "studio flash mesh", True)
    return FlashMesh(_cols(vert, "x", "y", "z"), faces, _cols(vert, "nx", "ny", "nz"),
                     _cols(vert, "clear_r", "clear_g", "clear_b"), _cols(vert, "filtered_r", "filtered_g", "filtered_b"),
                     vert["confidence"].astype(np.float32), vert["support"].astype(np.uint8), take, flash, meta)


def write_cloud_ply(path: str | Path, cloud: DualColourCloud, *, take: str, flash: int, meta: dict | None = None,
                    frame: str = "rig") -> Path:
    """Write the pairs' dual-colour cloud of a flash (see the module docstring); returns the path."""
    p, nrm, c, f = cloud.points, cloud.normals, cloud.clear, cloud.filtered
    columns = {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2], "nx": nrm[:, 0], "ny": nrm[:, 1], "nz": nrm[:, 2],
               "clear_r": c[:, 0], "clear_g": c[:, 1], "clear_b": c[:, 2],
               "filtered_r": f[:, 0], "filtered_g": f[:, 1], "filtered_b": f[:, 2],
               "confidence": cloud.confidence, "pair": cloud.pair, "u": cloud.pixel[:, 0], "v": cloud.pixel[:, 1]}
    return _write(path, CLOUD_FORMAT, take, flash, meta or {}, frame, _CLOUD, columns, None)


def read_cloud_ply(path: str | Path) -> tuple[DualColourCloud, dict]:
    """(cloud, header: take, flash, meta) of a file written by :func:`write_cloud_ply`."""
    vert, _, take, flash, meta = _read(path, CLOUD_FORMAT, _CLOUD, "studio cloud", False)
    cloud = DualColourCloud(_cols(vert, "x", "y", "z"), _cols(vert, "nx", "ny", "nz"),
                            _cols(vert, "clear_r", "clear_g", "clear_b"),
                            _cols(vert, "filtered_r", "filtered_g", "filtered_b"),
                            vert["confidence"].astype(np.float32), vert["pair"].astype(np.int16),
                            _cols(vert, "u", "v"))
    return cloud, {"take": take, "flash": flash, "meta": meta}
