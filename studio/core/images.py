"""Reading and writing textures and maps: OpenEXR (float), 16-bit PNG and TIFF.

Textures are returned as float32 (H, W, C) in *linear* units: EXR values as stored; integer
PNG/TIFF scaled to [0, 1] by their full code range (8- or 16-bit), so a 16-bit texture's 65535
reads 1.0 and counts as saturated. The studio's texture pairs are linear and white-balanced (the
pixel convention of :mod:`studio.core.primaries`): integer files hold those values directly, no
gamma — so :func:`read_texture_pair` refuses 8-bit files, which are display (sRGB) images. Writes are atomic (temporary file, then rename): a crash never leaves half a map.

Every failure is an :class:`ImageError` whose message names the file and what is wrong.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ImageError", "Texture", "read_image", "write_image", "read_texture_pair", "check_map_folder", "write_maps",
           "MAP_UNITS"]

#: units of each exported map (written to EXR headers and the PNG sidecar)
MAP_UNITS = {"hemoglobin": "volume fraction of blood in the dermis",
             "melanin": "volume fraction of melanosomes in the epidermis",
             "specular": "specular weight (pixel units)", "diffuse": "diffuse weight (pixel units)",
             "residual": "RMS residual (pixel units)", "uncertainty": "1-sigma of hemoglobin (volume fraction)",
             "delta_hemoglobin": "hemoglobin minus the reference frame's (volume fraction)",
             "relative_change": "hemoglobin / the reference frame's − 1 (fraction)",
             "status": "0 ok, 1 NaN/inf, 2 zero/negative, 3 saturated, 4 at lookup range, 5 no reference"}


class ImageError(ValueError):
    """An image could not be read or written; the message names the file."""


@dataclass
class Texture:
    """A decoded image: float32 pixels (H, W, C) and where saturation starts (linear units)."""

    pixels: np.ndarray
    path: Path
    saturation: float  # values ≥ this are clipped by the encoding (inf for float files)
    source_dtype: str


def _cv2():
    import cv2

    return cv2


def read_image(path: str | Path) -> Texture:
    """Decode an EXR, PNG or TIFF file into float32 (H, W, C) linear pixels."""
    path = Path(path)
    if not path.exists():
        raise ImageError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ImageError(f"{path}: file is empty")
    suffix = path.suffix.lower()
    if suffix == ".exr":
        return _read_exr(path)
    if suffix not in (".png", ".tif", ".tiff"):
        raise ImageError(f"{path}: unsupported image type {suffix!r} (use .exr, .png, .tif)")
    cv2 = _cv2()
    data = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if data is None:
        raise ImageError(f"{path}: not a readable {suffix[1:].upper()} image (corrupt or truncated?)")
    if data.ndim == 2:
        data = data[..., None]
    if data.shape[2] in (3, 4):  # OpenCV stores BGR(A)
        data = np.concatenate([data[..., 2::-1], data[..., 3:]], axis=2)
    dtype = str(data.dtype)
    if data.dtype == np.uint8:
        pixels, sat = data.astype(np.float32) / 255.0, 1.0
    elif data.dtype == np.uint16:
        pixels, sat = data.astype(np.float32) / 65535.0, 1.0
    elif data.dtype in (np.float32, np.float64):
        pixels, sat = data.astype(np.float32), np.inf
    else:
        raise ImageError(f"{path}: unsupported sample type {dtype}")
    return Texture(np.ascontiguousarray(pixels), path, sat, dtype)


def _read_exr(path: Path) -> Texture:
    import OpenEXR

    try:
        with OpenEXR.File(str(path), separate_channels=True) as f:
            channels = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
    except Exception as exc:  # the binding raises plain RuntimeError on corrupt files
        raise ImageError(f"{path}: not a readable OpenEXR file ({exc})") from None
    if not channels:
        raise ImageError(f"{path}: EXR file has no channels")
    order = [c for c in ("R", "G", "B", "A") if c in channels] or sorted(channels)
    order += [c for c in sorted(channels) if c not in order]
    planes = [channels[c].astype(np.float32) for c in order]
    if len({p.shape for p in planes}) != 1:
        raise ImageError(f"{path}: EXR channels have different sizes")
    return Texture(np.ascontiguousarray(np.stack(planes, axis=-1)), path, np.inf, "float")


def _atomic_target(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def write_image(path: str | Path, pixels: np.ndarray, *, channel_names: list[str] | None = None,
                attributes: dict[str, str] | None = None) -> Path:
    """Write (H, W) or (H, W, C) pixels: EXR as float32; PNG/TIFF as 16-bit (values clipped to
    [0, 1] and scaled to 65535). ``attributes`` become EXR header strings."""
    path = Path(path)
    arr = np.asarray(pixels)
    if arr.ndim == 2:
        arr = arr[..., None]
    if arr.ndim != 3:
        raise ImageError(f"{path}: pixels must be (H, W) or (H, W, C), got {arr.shape}")
    tmp = _atomic_target(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".exr":
            import OpenEXR

            names = channel_names or (["Y"] if arr.shape[2] == 1 else list("RGBA")[: arr.shape[2]]
                                      if arr.shape[2] <= 4 else [f"C{i}" for i in range(arr.shape[2])])
            if len(names) != arr.shape[2]:
                raise ImageError(f"{path}: {len(names)} channel names for {arr.shape[2]} channels")
            header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
            for key, value in (attributes or {}).items():
                header[key] = str(value)
            chans = {n: np.ascontiguousarray(arr[..., i], dtype=np.float32) for i, n in enumerate(names)}
            OpenEXR.File(header, chans).write(str(tmp))
        elif suffix in (".png", ".tif", ".tiff"):
            cv2 = _cv2()
            if arr.shape[2] not in (1, 3, 4):
                raise ImageError(f"{path}: PNG/TIFF need 1, 3 or 4 channels, got {arr.shape[2]}")
            finite = np.nan_to_num(arr.astype(np.float64), nan=0.0, posinf=1.0, neginf=0.0)
            codes = np.round(np.clip(finite, 0.0, 1.0) * 65535.0).astype(np.uint16)
            if codes.shape[2] in (3, 4):
                codes = np.concatenate([codes[..., 2::-1], codes[..., 3:]], axis=2)
            if not cv2.imwrite(str(tmp), codes if codes.shape[2] > 1 else codes[..., 0]):
                raise ImageError(f"{path}: OpenCV could not write the file")
        else:
            raise ImageError(f"{path}: unsupported image type {suffix!r} (use .exr, .png, .tif)")
        tmp.replace(path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def read_texture_pair(clear: str | Path, filtered: str | Path) -> tuple[np.ndarray, float]:
    """Load a clear and a filtered RGB texture of the same layout → ((H, W, 6) float32, saturation).

    The six channels are (R, G, B, Rf, Gf, Bf). Alpha channels are dropped. 8-bit files are
    refused (:class:`ImageError`): they are display-encoded, not linear.
    """
    a, b = read_image(clear), read_image(filtered)
    for tex in (a, b):
        if tex.source_dtype == "uint8":
            # 8-bit files are display images: sRGB-encoded (IEC 61966-2-1), not linear light.
            # Read as linear they bias every map (issue 14 measured hemoglobin −37 %, specular ×100);
            # 8 bits cannot hold a linear texture's shadows anyway
            raise ImageError(f"{tex.path}: an 8-bit image is a display image (sRGB-encoded), not the "
                             "linear texture the inversion needs; export the texture as linear 16-bit "
                             "PNG/TIFF or EXR")
        if tex.pixels.shape[2] < 3:
            raise ImageError(f"{tex.path}: a texture needs RGB channels, found {tex.pixels.shape[2]}")
    if a.pixels.shape[:2] != b.pixels.shape[:2]:
        raise ImageError(f"texture sizes differ: {a.path.name} is {a.pixels.shape[1]}×{a.pixels.shape[0]}, "
                         f"{b.path.name} is {b.pixels.shape[1]}×{b.pixels.shape[0]}; "
                         "both textures must share one UV layout")
    six = np.concatenate([a.pixels[..., :3], b.pixels[..., :3]], axis=2)
    return np.ascontiguousarray(six), min(a.saturation, b.saturation)


def check_map_folder(folder: str | Path) -> Path:
    """``folder`` as a place :func:`write_maps` can write to, checked before any work is done:
    an existing file, a file on the way to it, or a folder that cannot be written raises
    :class:`ImageError` (naming it). Creates nothing."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ImageError(f"{folder}: is a file, not a folder for the maps; give a folder (it is made if missing)")
    probe = folder
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ImageError(f"{folder}: cannot be made, {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ImageError(f"{folder}: cannot be written ({probe} is not writable)")
    return folder


def write_maps(folder: str | Path, maps: dict[str, np.ndarray], formats=("exr",),
               provenance: dict | None = None) -> list[Path]:
    """Write named 2-D maps as ``<name>.exr`` (float, units in the header) and/or ``<name>.png``
    (16-bit; each map scaled by its own range, recorded with units in ``maps.json``).

    Returns the written paths. ``provenance`` (JSON-able) is stored in ``maps.json``.
    """
    folder = check_map_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    index: dict = {"maps": {}, "provenance": provenance or {}}
    for name, arr in maps.items():
        arr = np.asarray(arr, dtype=np.float32)
        entry: dict = {"units": MAP_UNITS.get(name, ""), "shape": list(arr.shape)}
        if "exr" in formats:
            written.append(write_image(folder / f"{name}.exr", arr, channel_names=["Y"],
                                       attributes={"studio_map": name, "studio_units": entry["units"]}))
            entry["exr"] = f"{name}.exr"
        if "png" in formats or "png16" in formats:
            finite = arr[np.isfinite(arr)]
            lo = float(finite.min()) if finite.size else 0.0
            hi = float(finite.max()) if finite.size else 1.0
            scale = hi - lo if hi > lo else 1.0
            written.append(write_image(folder / f"{name}.png", (arr - lo) / scale))
            entry["png"] = {"file": f"{name}.png", "decode": "value = code / 65535 * scale + offset",
                            "scale": scale, "offset": lo, "nan_written_as": "code 0"}
        index["maps"][name] = entry
    tmp = folder / ".maps.json.tmp"
    tmp.write_text(json.dumps(index, indent=1))
    tmp.replace(folder / "maps.json")
    written.append(folder / "maps.json")
    return written
