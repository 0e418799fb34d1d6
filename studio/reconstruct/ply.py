"""The flash mesh on disk: binary little-endian PLY in rig millimetres with six-primary colour.

Per vertex: ``x y z`` (float, mm, rig frame), ``nx ny nz``, ``clear_r clear_g clear_b`` and
``filtered_r filtered_g filtered_b`` (float, camera-linear RGB of the clear and the filtered
camera — the six primaries), ``confidence`` (float, 0–1), ``support`` (uchar, pairs that saw
it). Faces: ``vertex_indices`` (uchar count, int indices). Header comments carry the provenance:
``studio-reconstruction 1``, ``take <name>``, ``flash <index>``, ``units mm``, ``frame <name>``
and one ``meta <key> <json>`` per extra entry. Any PLY reader opens it (Blender, MeshLab,
trimesh, VTK); the colour properties are ordinary float properties.

Writes are atomic (temporary file, rename): a killed process leaves the previous file or none.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from studio.reconstruct.mesh import FlashMesh
from studio.session.atomic import atomic_path

__all__ = ["write_flash_ply", "read_flash_ply", "PLY_FORMAT", "PlyError"]

PLY_FORMAT = "studio-reconstruction 1"
_VERTEX = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
           ("clear_r", "<f4"), ("clear_g", "<f4"), ("clear_b", "<f4"),
           ("filtered_r", "<f4"), ("filtered_g", "<f4"), ("filtered_b", "<f4"),
           ("confidence", "<f4"), ("support", "u1")]
_PLY_NAME = {"<f4": "float", "u1": "uchar"}


class PlyError(ValueError):
    """A PLY file that is not a studio flash mesh (names the file and the problem)."""


def write_flash_ply(path: str | Path, mesh: FlashMesh, frame: str = "rig") -> Path:
    """Write ``mesh`` (see the module docstring); returns the path."""
    n = mesh.n_vertices
    vert = np.zeros(n, dtype=_VERTEX)
    for name, col in (("x", mesh.vertices[:, 0]), ("y", mesh.vertices[:, 1]), ("z", mesh.vertices[:, 2]),
                      ("nx", mesh.normals[:, 0]), ("ny", mesh.normals[:, 1]), ("nz", mesh.normals[:, 2]),
                      ("clear_r", mesh.clear[:, 0]), ("clear_g", mesh.clear[:, 1]), ("clear_b", mesh.clear[:, 2]),
                      ("filtered_r", mesh.filtered[:, 0]), ("filtered_g", mesh.filtered[:, 1]),
                      ("filtered_b", mesh.filtered[:, 2]), ("confidence", mesh.confidence), ("support", mesh.support)):
        vert[name] = col
    faces = np.zeros(mesh.n_faces, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = mesh.faces
    comments = [PLY_FORMAT, f"take {mesh.take}", f"flash {int(mesh.flash)}", "units mm", f"frame {frame}"]
    comments += [f"meta {k} {json.dumps(v, separators=(',', ':'))}" for k, v in sorted(mesh.meta.items())]
    for c in comments:
        if "\n" in c or "\r" in c:
            raise ValueError(f"PLY comment with a line break: {c!r}")
    props = "".join(f"property {_PLY_NAME[t]} {name}\n" for name, t in _VERTEX)
    header = ("ply\nformat binary_little_endian 1.0\n" + "".join(f"comment {c}\n" for c in comments)
              + f"element vertex {n}\n{props}element face {mesh.n_faces}\n"
              "property list uchar int vertex_indices\nend_header\n").encode("utf-8")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(vert.tobytes())
            fh.write(faces.tobytes())
    return Path(path)


def read_flash_ply(path: str | Path) -> FlashMesh:
    """Read a file written by :func:`write_flash_ply` (validates the layout; raises :class:`PlyError`)."""
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header\n")
    if not data.startswith(b"ply\n") or end < 0:
        raise PlyError(f"{path}: not a PLY file")
    header = data[:end].decode("utf-8", "replace").splitlines()
    body = data[end + len(b"end_header\n"):]
    if "format binary_little_endian 1.0" not in header:
        raise PlyError(f"{path}: not binary little-endian")
    comments = [h[len("comment "):] for h in header if h.startswith("comment ")]
    if PLY_FORMAT not in comments:
        raise PlyError(f"{path}: not a studio flash mesh (no '{PLY_FORMAT}' comment)")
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
        nf = int(next(h for h in header if h.startswith("element face")).split()[2])
    except (StopIteration, IndexError, ValueError):
        raise PlyError(f"{path}: vertex/face counts missing") from None
    props = [h.split()[2] for h in header if h.startswith("property ") and not h.startswith("property list")]
    if props != [name for name, _ in _VERTEX]:
        raise PlyError(f"{path}: unexpected vertex properties {props}")
    vsize = np.dtype(_VERTEX).itemsize * nv
    fdt = np.dtype([("n", "u1"), ("i", "<i4", (3,))])
    if len(body) < vsize + fdt.itemsize * nf:
        raise PlyError(f"{path}: truncated ({len(body)} bytes of {vsize + fdt.itemsize * nf})")
    vert = np.frombuffer(body, dtype=_VERTEX, count=nv)
    faces = np.frombuffer(body, dtype=fdt, count=nf, offset=vsize)
    if nf and (faces["n"] != 3).any():
        raise PlyError(f"{path}: faces must be triangles")
    idx = faces["i"].astype(np.int32)
    if nf and (idx.min() < 0 or idx.max() >= nv):
        raise PlyError(f"{path}: face indices outside the {nv} vertices")

    def cols(*names):
        return np.stack([vert[n] for n in names], axis=1).astype(np.float32)

    return FlashMesh(cols("x", "y", "z"), idx.reshape(-1, 3), cols("nx", "ny", "nz"),
                     cols("clear_r", "clear_g", "clear_b"), cols("filtered_r", "filtered_g", "filtered_b"),
                     vert["confidence"].astype(np.float32), vert["support"].astype(np.uint8), take, flash, meta)
