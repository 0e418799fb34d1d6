"""Where a session's reconstruction lives, and the artifact kinds it records (no heavy imports:
the step registry and the viewer read these without loading the pipeline).

    reconstruction/<take>/flash-NNNN.ply          the flash's mesh (kind ``flash-mesh``)
    reconstruction/<take>/flash-NNNN-cloud.ply    the pairs' dual-colour clouds (kind ``flash-cloud``)
    reconstruction/<take>/summary.json            the run's summary (kind ``reconstruction``)

Artifact names: ``mesh-<take>-NNNN``, ``cloud-<take>-NNNN``, ``reconstruction-<take>``; every one
has ``params["take"]``, the flash ones ``params["flash"]``. File formats: :mod:`studio.reconstruct.ply`.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["FOLDER", "MESH_KIND", "CLOUD_KIND", "SUMMARY_KIND", "flash_path", "cloud_path", "flash_artifacts"]

FOLDER = "reconstruction"
MESH_KIND = "flash-mesh"
CLOUD_KIND = "flash-cloud"
SUMMARY_KIND = "reconstruction"


def flash_path(out_dir: str | Path, take: str, flash: int) -> Path:
    return Path(out_dir) / take / f"flash-{int(flash):04d}.ply"


def cloud_path(out_dir: str | Path, take: str, flash: int) -> Path:
    return Path(out_dir) / take / f"flash-{int(flash):04d}-cloud.ply"


def flash_artifacts(manifest, take: str | None = None) -> dict[str, dict[int, dict[str, str]]]:
    """take → flash → {"mesh": session-relative path, "cloud": path (if recorded)}, from the
    manifest's artifacts (only the takes that have a mesh; flashes in order)."""
    out: dict[str, dict[int, dict[str, str]]] = {}
    for a in manifest.artifacts:
        if a.kind not in (MESH_KIND, CLOUD_KIND) or not isinstance(a.params, dict):
            continue
        t, f = a.params.get("take"), a.params.get("flash")
        if t is None or f is None or (take is not None and t != take):
            continue
        out.setdefault(str(t), {}).setdefault(int(f), {})["mesh" if a.kind == MESH_KIND else "cloud"] = a.path
    return {t: dict(sorted((f, v) for f, v in fl.items() if "mesh" in v)) for t, fl in out.items()
            if any("mesh" in v for v in fl.values())}
