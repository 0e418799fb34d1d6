"""OpenEXR images (float maps: depth, chromophore maps, linear frames), written atomically.

Channels are given and returned as a name → (H, W) array mapping. The OpenEXR 3 Python binding
merges R, G, B (and A) into one (H, W, 3|4) array on read; :func:`read_exr` splits them back.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from studio.session.atomic import atomic_path

__all__ = ["write_exr", "read_exr"]

_COMPRESSIONS = ("zip", "pxr24", "piz", "none")


def write_exr(path: str | Path, channels: dict[str, np.ndarray], compression: str = "zip",
              half: bool = False, durable: bool = True) -> Path:
    """Write float channels (each (H, W)) to an EXR file atomically.

    ``compression``: "zip" (lossless), "pxr24" (float32 rounded to 24 bits, lossless for half),
    "piz", "none". ``half`` stores 16-bit floats. ``durable``: see
    :func:`studio.session.atomic.atomic_path`.
    """
    import OpenEXR

    if compression not in _COMPRESSIONS:
        raise ValueError(f"compression must be one of {_COMPRESSIONS}, got {compression!r}")
    if not channels:
        raise ValueError("an EXR image needs at least one channel")
    shapes = {np.shape(a) for a in channels.values()}
    if len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"all channels must be 2-D arrays of one shape, got {sorted(shapes)}")
    comp = {"zip": OpenEXR.ZIP_COMPRESSION, "pxr24": OpenEXR.PXR24_COMPRESSION,
            "piz": OpenEXR.PIZ_COMPRESSION, "none": OpenEXR.NO_COMPRESSION}[compression]
    dtype = np.float16 if half else np.float32
    data = {k: np.ascontiguousarray(v, dtype=dtype) for k, v in channels.items()}
    header = {"compression": comp, "type": OpenEXR.scanlineimage}
    with atomic_path(path, durable=durable) as tmp:
        with OpenEXR.File(header, data) as f:
            f.write(str(tmp))
    return Path(path)


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """All channels of an EXR file as float32 (H, W) arrays, by name."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such EXR file: {path}")
    try:
        with OpenEXR.File(str(path)) as f:
            raw = {k: np.array(c.pixels) for k, c in f.channels().items()}
    except Exception as exc:  # the binding raises plain RuntimeError/OSError on bad files
        raise ValueError(f"{path}: not a readable EXR image ({exc})") from None
    out: dict[str, np.ndarray] = {}
    for name, a in raw.items():
        if a.ndim == 3:  # merged RGB / RGBA
            for i, ch in enumerate(name):
                out[ch] = a[..., i].astype(np.float32)
        else:
            out[name] = a.astype(np.float32)
    return out
