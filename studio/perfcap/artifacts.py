"""Where a session's performance capture lives, and the artifact kinds it records (no heavy imports).

    perfcap/reference.npz                   the reference mesh with its UV atlas (kind ``perfcap-reference``)
    perfcap/<take>/flash-NNNN/mesh.obj      the tracked mesh, its .mtl and clear.png (kind ``perfcap-mesh``)
    perfcap/<take>/flash-NNNN/textures.exr  clear R G B, filtered Rf Gf Bf, contribution, valid (``perfcap-textures``)
    perfcap/<take>/flash-NNNN/maps/         chromophore maps as EXR, units in the headers (``perfcap-maps``)
    perfcap/<take>/<take>.usda              the take as one time-sampled mesh (``perfcap-usd``)
    perfcap/<take>/summary.json             per flash: tracking, texture and map figures (``perfcap``)
    exports/<take>/<name>.export.json       a ``studio export`` record, and the scene when inside the
                                            session (``perfcap-export``, :mod:`studio.perfcap.export_take`)

Every artifact has ``params["take"]``; the per-flash ones ``params["flash"]``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["FOLDER", "REFERENCE_KIND", "MESH_KIND", "TEXTURES_KIND", "MAPS_KIND", "USD_KIND", "SUMMARY_KIND",
           "flash_dir", "reference_path"]

FOLDER = "perfcap"
REFERENCE_KIND = "perfcap-reference"
MESH_KIND = "perfcap-mesh"
TEXTURES_KIND = "perfcap-textures"
MAPS_KIND = "perfcap-maps"
USD_KIND = "perfcap-usd"
SUMMARY_KIND = "perfcap"


def reference_path(out_dir: str | Path) -> Path:
    return Path(out_dir) / "reference.npz"


def flash_dir(out_dir: str | Path, take: str, flash: int) -> Path:
    return Path(out_dir) / take / f"flash-{int(flash):04d}"
