"""Triangle meshes with UVs: PLY (ASCII or binary) and Wavefront OBJ, read and written.

The virtual subject can be any user mesh with UVs in the face layout's convention (u across the
face toward the subject's left, v up). Reading validates: faces must index existing vertices,
UVs must exist (per vertex in PLY: ``u v``, ``s t`` or ``texture_u texture_v``; ``vt`` in OBJ),
polygons are fan-triangulated. OBJ vertices with several UVs (seams) are split. Units are
whatever the file uses — the studio works in millimetres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from studio.session.atomic import atomic_path
from studio.synth.face_mesh import FaceMesh

__all__ = ["MeshError", "read_mesh", "write_ply", "write_obj", "read_ply", "read_obj"]


class MeshError(ValueError):
    """A mesh file that cannot be used (names the file and what is wrong)."""


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def write_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY with float x y z (and u v), faces as uchar-count int lists."""
    v = np.asarray(vertices, dtype="<f4")
    f = np.asarray(faces, dtype="<i4")
    props = "property float x\nproperty float y\nproperty float z\n"
    if uv is not None:
        props += "property float u\nproperty float v\n"
        vdata = np.concatenate([v, np.asarray(uv, dtype="<f4")], axis=1)
    else:
        vdata = v
    header = (f"ply\nformat binary_little_endian 1.0\ncomment six-primary studio\n"
              f"element vertex {len(v)}\n{props}element face {len(f)}\n"
              f"property list uchar int vertex_indices\nend_header\n").encode("ascii")
    fdata = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    fdata["n"] = 3
    fdata["i"] = f
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header)
            fh.write(np.ascontiguousarray(vdata).tobytes())
            fh.write(fdata.tobytes())
    return Path(path)


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray, uv: np.ndarray | None = None) -> Path:
    """Wavefront OBJ (per-vertex UVs, so ``f a/a b/b c/c``)."""
    lines = ["# six-primary studio"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(vertices, float)]
    if uv is not None:
        lines += [f"vt {s:.7g} {t:.7g}" for s, t in np.asarray(uv, float)]
        lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in np.asarray(faces)]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces)]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return Path(path)


def _fan(poly: list[int]) -> list[tuple[int, int, int]]:
    return [(poly[0], poly[i], poly[i + 1]) for i in range(1, len(poly) - 1)]


def read_ply(path: str | Path) -> FaceMesh:
    path = Path(path)
    data = path.read_bytes()
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshError(f"{path}: not a PLY file (no 'ply' magic or 'end_header')")
    nl = data.index(b"\n", end)
    header = data[:nl].decode("ascii", "replace").splitlines()
    body = data[nl + 1:]
    fmt = None
    elements: list[dict] = []
    for line in header:
        tok = line.split()
        if not tok:
            continue
        if tok[0] == "format":
            fmt = tok[1]
        elif tok[0] == "element":
            elements.append({"name": tok[1], "count": int(tok[2]), "props": []})
        elif tok[0] == "property" and elements:
            if tok[1] == "list":
                elements[-1]["props"].append((tok[4], "list", tok[2], tok[3]))
            else:
                if tok[1] not in _PLY_TYPES:
                    raise MeshError(f"{path}: unknown PLY property type {tok[1]!r}")
                elements[-1]["props"].append((tok[2], tok[1]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise MeshError(f"{path}: unsupported PLY format {fmt!r}")
    verts = faces = None
    cols: dict[str, np.ndarray] = {}
    if fmt == "ascii":
        tokens = body.decode("ascii", "replace").split()
        pos = 0
        for el in elements:
            if el["name"] == "vertex":
                n_p = len(el["props"])
                arr = np.array(tokens[pos:pos + n_p * el["count"]], dtype=float).reshape(el["count"], n_p)
                pos += n_p * el["count"]
                cols = {p[0]: arr[:, i] for i, p in enumerate(el["props"])}
            elif el["name"] == "face":
                polys = []
                for _ in range(el["count"]):
                    k = int(tokens[pos])
                    polys += _fan([int(t) for t in tokens[pos + 1:pos + 1 + k]])
                    pos += 1 + k
                faces = np.array(polys, dtype=np.int64).reshape(-1, 3)
            else:
                raise MeshError(f"{path}: ASCII PLY element {el['name']!r} not supported")
    else:
        end_c = "<" if fmt == "binary_little_endian" else ">"
        pos = 0
        for el in elements:
            if all(len(p) == 2 for p in el["props"]):
                dt = np.dtype([(p[0], end_c + _PLY_TYPES[p[1]]) for p in el["props"]])
                arr = np.frombuffer(body, dtype=dt, count=el["count"], offset=pos)
                pos += dt.itemsize * el["count"]
                if el["name"] == "vertex":
                    cols = {name: arr[name].astype(float) for name in dt.names}
            elif el["name"] == "face" and len(el["props"]) == 1:
                _, _, ct, it = el["props"][0]
                ct_dt, it_dt = np.dtype(end_c + _PLY_TYPES[ct]), np.dtype(end_c + _PLY_TYPES[it])
                first = np.frombuffer(body, ct_dt, 1, pos)[0] if el["count"] else 3
                rec = np.dtype([("n", ct_dt), ("i", it_dt, (int(first),))])
                arr = np.frombuffer(body, rec, el["count"], pos)
                if np.all(arr["n"] == first):
                    pos += rec.itemsize * el["count"]
                    faces = np.concatenate([arr["i"][:, [0, i, i + 1]] for i in range(1, int(first) - 1)])
                else:  # mixed polygon sizes: walk them
                    polys = []
                    for _ in range(el["count"]):
                        k = int(np.frombuffer(body, ct_dt, 1, pos)[0])
                        pos += ct_dt.itemsize
                        polys += _fan(list(np.frombuffer(body, it_dt, k, pos)))
                        pos += it_dt.itemsize * k
                    faces = np.array(polys, dtype=np.int64).reshape(-1, 3)
            else:
                raise MeshError(f"{path}: binary PLY element {el['name']!r} with list properties not supported")
    if not cols or faces is None:
        raise MeshError(f"{path}: needs vertex and face elements")
    verts = np.stack([cols["x"], cols["y"], cols["z"]], axis=1)
    for a, b in (("u", "v"), ("s", "t"), ("texture_u", "texture_v")):
        if a in cols and b in cols:
            uv = np.stack([cols[a], cols[b]], axis=1)
            break
    else:
        raise MeshError(f"{path}: the mesh has no per-vertex UVs (u v, s t or texture_u texture_v)")
    return _checked(path, verts, faces, uv)


def read_obj(path: str | Path) -> FaceMesh:
    path = Path(path)
    v, vt, out_v, out_uv, faces = [], [], [], [], []
    index: dict[tuple[int, int], int] = {}
    for lineno, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        try:
            if tok[0] == "v":
                v.append([float(t) for t in tok[1:4]])
            elif tok[0] == "vt":
                vt.append([float(t) for t in tok[1:3]])
            elif tok[0] == "f":
                poly = []
                for corner in tok[1:]:
                    parts = corner.split("/")
                    vi = int(parts[0])
                    ti = int(parts[1]) if len(parts) > 1 and parts[1] else 0
                    vi = vi - 1 if vi > 0 else len(v) + vi
                    if ti == 0:
                        raise MeshError(f"{path}:{lineno}: face corner {corner!r} has no UV index")
                    ti = ti - 1 if ti > 0 else len(vt) + ti
                    key = (vi, ti)
                    if key not in index:
                        if not (0 <= vi < len(v) and 0 <= ti < len(vt)):
                            raise MeshError(f"{path}:{lineno}: face corner {corner!r} refers to a missing vertex/UV")
                        index[key] = len(out_v)
                        out_v.append(v[vi])
                        out_uv.append(vt[ti])
                    poly.append(index[key])
                faces += _fan(poly)
        except ValueError as exc:
            if isinstance(exc, MeshError):
                raise
            raise MeshError(f"{path}:{lineno}: cannot parse {line.strip()!r}") from None
    if not faces:
        raise MeshError(f"{path}: no faces")
    if not vt:
        raise MeshError(f"{path}: the mesh has no UVs (vt lines)")
    if len(v) == len(vt) and all(vi == ti for vi, ti in index):
        # one UV per vertex (as the studio writes): keep the file's vertex order
        order = np.empty(len(out_v), dtype=np.int64)
        for (vi, _), k in index.items():
            order[k] = vi
        return _checked(path, np.array(v), order[np.array(faces)], np.array(vt))
    return _checked(path, np.array(out_v), np.array(faces), np.array(out_uv))


def _checked(path, verts, faces, uv) -> FaceMesh:
    verts = np.asarray(verts, float)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if not np.all(np.isfinite(verts)) or not np.all(np.isfinite(uv)):
        raise MeshError(f"{path}: non-finite vertex positions or UVs")
    if faces.size and (faces.min() < 0 or faces.max() >= len(verts)):
        raise MeshError(f"{path}: faces index vertices outside 0..{len(verts) - 1}")
    return FaceMesh(verts.astype(np.float32), faces.astype(np.int32), np.asarray(uv, np.float32), None)


def read_mesh(path: str | Path) -> FaceMesh:
    """Read a ``.ply`` or ``.obj`` mesh with UVs (raises :class:`MeshError` naming the problem)."""
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"{path}: no such mesh file")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        return read_ply(path)
    if suffix == ".obj":
        return read_obj(path)
    raise MeshError(f"{path}: unsupported mesh format {suffix!r} (use .ply or .obj)")
