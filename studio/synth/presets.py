"""Presets of the virtual shoot: resolution, length and fidelity.

``tiny`` is for tests (8 cameras at 320×240, ~12 frames per take, neutral + anger); ``demo`` is
the newcomer's first session (960×540, ~2 s of every expression); ``hd`` is full camcorder
resolution (1920×1080), streamed frame by frame.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

__all__ = ["Preset", "PRESETS", "preset", "ALL_EXPRESSIONS"]

ALL_EXPRESSIONS = ("neutral", "joy", "sadness", "surprise", "fear", "anger", "disgust")


@dataclass(frozen=True)
class Preset:
    name: str
    width: int
    height: int
    frames: int                       # flashes per take (each camera records them + dark lead-in/tail)
    expressions: tuple[str, ...]      # takes, in shooting order
    texture_size: int                 # UV maps (texels per side)
    mesh_resolution: int              # grid vertices per side (2·(n−1)² triangles)
    supersample: int                  # sub-pixels per pixel side (pixel integration) of the face
    chart_frames: int                 # flashes of each colour-chart recording
    board_frames: int                 # flashes of each pair's board sweep
    multispectral_size: tuple[int, int]
    crf: int = 18                     # H.264 quality
    blur_sigma: float = 0.5           # lens + optical low-pass blur, pixels
    target_supersample: int = 2       # sub-pixels of the charts and the board (sharp edges)
    rig_board_frames: int | None = None  # flashes of the rig-wide board sweep (None: board_frames)

    @property
    def rig_board_flashes(self) -> int:
        """Flashes of the rig-wide sweep: ``rig_board_frames``, never more than ``board_frames``
        (a preset shortened for a test shortens both)."""
        n = self.board_frames if self.rig_board_frames is None else int(self.rig_board_frames)
        return min(n, self.board_frames)

    def with_overrides(self, frames: int | None = None, expressions: tuple[str, ...] | None = None) -> "Preset":
        p = self
        if frames is not None:
            if frames < 1:
                raise ValueError(f"frames must be ≥ 1, got {frames}")
            p = replace(p, frames=int(frames))
        if expressions is not None:
            p = replace(p, expressions=tuple(expressions))
        return p

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS = {
    "tiny": Preset("tiny", 320, 240, 12, ("neutral", "anger"), 512, 161, 2, 4, 24, (160, 120), rig_board_frames=12),
    "demo": Preset("demo", 960, 540, 60, ALL_EXPRESSIONS, 1024, 161, 1, 8, 60, (320, 240), rig_board_frames=30),
    "hd": Preset("hd", 1920, 1080, 60, ALL_EXPRESSIONS, 2048, 257, 1, 8, 90, (640, 480), rig_board_frames=45),
}


def preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; presets: {', '.join(PRESETS)}") from None
