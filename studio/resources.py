"""Locate the data tables shipped in the top-level ``resources/`` folder.

The folder sits next to the ``studio`` package in a source checkout (``pip install -e .``) and is
bundled beside it by ``packaging/studio.spec``. ``STUDIO_RESOURCES`` overrides the location.
"""

from __future__ import annotations

import os
from pathlib import Path


def resources_dir() -> Path:
    """Return the resources folder, raising a clear error when it cannot be found."""
    env = os.environ.get("STUDIO_RESOURCES")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parent.parent / "resources")
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(
        "studio resources folder not found (looked in: "
        + ", ".join(str(p) for p in candidates)
        + "); set STUDIO_RESOURCES to the checkout's resources/ folder"
    )


def resource_path(*parts: str) -> Path:
    """Path of one file inside ``resources/``; raises FileNotFoundError naming it if absent."""
    path = resources_dir().joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"missing resource file: {path}")
    return path
