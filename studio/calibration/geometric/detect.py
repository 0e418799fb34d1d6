"""ChArUco corners in a camera's board frames (thesis §5.4; Garrido-Jurado et al. 2014).

A board is any :class:`cv2.aruco.CharucoBoard` — the virtual rig's, or a user's printed board of
any size and dictionary, described in the session's board capture as
``{"type": "charuco", "squares_x", "squares_y", "square_mm", "marker_mm", "dictionary"[, "legacy"]}``
(:func:`board_from_spec`). Boards printed by OpenCV before 4.6 need ``"legacy": true`` or no
corner is found (environment notes).

Per image, :func:`detect_corners`:

1. converts it to the detector's 8-bit grey (:func:`to_detector_grey`): a linear image (float) is
   normalised **per frame and per channel** by its 99.5th percentile and given a display gamma
   (1/2.2) — so a camera behind a colour filter, whose channels sit at other levels, looks like a
   clear one to the detector; a uint8 image (grey or BGR) is used as it is;
2. finds the markers and interpolates the chessboard corners with OpenCV 5's
   ``CharucoDetector.detectBoard`` (ids come back (N,) in 5.x; they are flattened either way);
   ``detectBoard`` refines the corners to sub-pixel itself (``cornerSubPix`` inside the
   interpolation): measured on the tiny virtual session against the true corners, a second
   ``cornerSubPix`` pass (windows 1–3 px, on the 8-bit or the float image) made them worse
   (median 0.12 → 0.14–0.27 px), so none is added;
3. drops corners in the rows where the strobe's flash is split between two frames: the assembled
   frame there holds up to half of the neighbouring flashes' light (``FlashFrame.purity``), a
   double exposure of a moving board (measured: corners in rows of purity < 0.6 err 0.4 px median
   and up to 4 px, against 0.11 px in pure rows);
4. checks the board is the declared one: marker ids outside the board's, many markers but no
   corner between them (the same markers laid out otherwise), or corners that no
   single homography of the declared layout maps (RMS > :data:`LAYOUT_RMS_SQUARES` of a square), mean another
   board — :class:`BoardMismatch` names the camera and recording.

Units: pixels, OpenCV convention (pixel centres at integer coordinates); board points in mm in
OpenCV's board frame (origin at the top-left corner, x right, y down, z into the board).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from studio.calibration.errors import CalibrationInputError

__all__ = ["BoardMismatch", "BoardDetection", "board_from_spec", "board_spec_text", "to_detector_grey",
           "detect_corners", "MIN_CORNERS", "LAYOUT_RMS_SQUARES"]

#: corners a view needs to take part (a pose has 6 unknowns; fewer than 8 corners of a plane give
#: a poorly conditioned one, and OpenCV's calibrateCamera needs ≥ 4 per view)
MIN_CORNERS = 8
#: a view whose corners no homography of the declared layout fits to this fraction of the corner
#: spacing (RMS) is taken for another board: lens distortion leaves ≲ 2 % of a square of
#: non-homography on the virtual rig's board, a wrong layout puts corners whole squares off
LAYOUT_RMS_SQUARES = 0.2
#: this many markers of the declared dictionary with not one chessboard corner interpolated between
#: them means another layout (on the declared board, two neighbouring markers give a corner)
MISMATCH_MARKERS = 6
#: a corner is kept when every row within a quarter square of it holds at least this share of its
#: own flash's light (the rest is the neighbouring flashes': a moving board seen twice)
MIN_PURITY = 0.99
#: percentile of a linear image mapped to white for the detector (speculars and the odd hot pixel
#: above it clip; a board's white squares sit below it)
WHITE_PERCENTILE = 99.5


class BoardMismatch(CalibrationInputError):
    """The images show another board than the session declares."""


@dataclass
class BoardDetection:
    """ChArUco corners found in one image.

    ``ids`` (N,) int32 corner ids; ``image_points`` (N, 2) float64 px; ``object_points`` (N, 3)
    float64 mm on the board; ``markers`` marker count found; ``view`` a name (recording:flash);
    ``note`` why nothing usable was found (empty when ``ok``).
    """

    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    markers: int = 0
    view: str = ""
    note: str = ""
    size: tuple[int, int] = (0, 0)
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.ids.size)

    @property
    def ok(self) -> bool:
        return self.n >= MIN_CORNERS


def board_from_spec(spec: dict) -> cv2.aruco.CharucoBoard:
    """A :class:`cv2.aruco.CharucoBoard` from a session's board description (module docstring).

    ``ValueError`` naming the field when the description is incomplete or names no dictionary.
    """
    if spec.get("type", "charuco") != "charuco":
        raise ValueError(f"board type {spec.get('type')!r} is not supported (only 'charuco')")
    try:
        sx, sy = int(spec["squares_x"]), int(spec["squares_y"])
        square, marker = float(spec["square_mm"]), float(spec["marker_mm"])
        name = str(spec["dictionary"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"board description {spec} lacks or misstates {e}; it needs squares_x, squares_y, "
                         "square_mm, marker_mm, dictionary") from None
    if not hasattr(cv2.aruco, name):
        raise ValueError(f"board dictionary {name!r} is not an OpenCV ArUco dictionary (e.g. DICT_4X4_50)")
    if not (marker < square and sx >= 2 and sy >= 2):
        raise ValueError(f"board {sx}×{sy} squares of {square} mm with {marker} mm markers is not a ChArUco board")
    board = cv2.aruco.CharucoBoard((sx, sy), square, marker, cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)))
    if spec.get("legacy"):
        board.setLegacyPattern(True)
    return board


def board_spec_text(board: cv2.aruco.CharucoBoard) -> str:
    sx, sy = board.getChessboardSize()
    return f"{sx}×{sy} squares of {board.getSquareLength():g} mm, markers {board.getMarkerLength():g} mm"


def to_detector_grey(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(8-bit grey for the marker detector, float32 grey in [0, 1] for the corner refinement).

    ``image``: (H, W) or (H, W, 3) — uint8 codes (used as they are; BGR or RGB alike, channels
    averaged) or float linear values (normalised per frame and channel, then gamma 1/2.2).
    """
    a = np.asarray(image)
    if a.dtype == np.uint8:
        g = a.astype(np.float32).mean(axis=2) if a.ndim == 3 else a.astype(np.float32)
        g /= 255.0
    else:
        a = a.astype(np.float32)
        chans = a[..., None] if a.ndim == 2 else a
        scale = np.percentile(chans.reshape(-1, chans.shape[-1])[::7], WHITE_PERCENTILE, axis=0)
        scale = np.where(scale > 0, scale, 1.0).astype(np.float32)
        g = np.clip(chans / scale, 0.0, 1.0).mean(axis=2)
        g = np.power(g, 1.0 / 2.2, dtype=np.float32)
    return np.clip(np.rint(g * 255.0), 0, 255).astype(np.uint8), g.astype(np.float32)


def _detector(board: cv2.aruco.CharucoBoard) -> cv2.aruco.CharucoDetector:
    cp = cv2.aruco.CharucoParameters()
    cp.tryRefineMarkers = True   # recover markers the first pass missed, from the board layout
    dp = cv2.aruco.DetectorParameters()
    return cv2.aruco.CharucoDetector(board, cp, dp)


def _spacing_px(obj: np.ndarray, img: np.ndarray, square: float) -> float:
    """Image distance (px) of one square near the detected corners (from their homography)."""
    if len(obj) < 4:
        return 16.0
    H, _ = cv2.findHomography(obj[:, :2], img, 0)
    if H is None:
        return 16.0
    c = obj[:1, :2]
    p = cv2.perspectiveTransform(np.concatenate([c, c + [square, 0], c + [0, square]]).reshape(-1, 1, 2), H)
    p = p.reshape(3, 2)
    return float(min(np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[2] - p[0])))


def _spread(obj: np.ndarray) -> bool:
    """Corners span two dimensions of the board (a homography of them is determined)."""
    c = obj[:, :2] - obj[:, :2].mean(axis=0)
    sv = np.linalg.svd(c, compute_uv=False)
    return sv.size == 2 and sv[1] > 0.25 * sv[0]


def detect_corners(image: np.ndarray, board: cv2.aruco.CharucoBoard, *, view: str = "",
                   where: str = "", detector: cv2.aruco.CharucoDetector | None = None,
                   row_purity: np.ndarray | None = None) -> BoardDetection:
    """ChArUco corners of ``board`` in ``image`` (module docstring).

    ``where`` (e.g. "camera cam3, recording calibration-board-pair2") goes into a
    :class:`BoardMismatch` message. A view with no or too few corners is returned with ``note``.
    ``row_purity`` (H,): the assembled frame's per-row share of its own flash
    (:attr:`studio.sync.reader.FlashFrame.purity`); corners within a quarter square of a row below
    :data:`MIN_PURITY` are dropped.
    """
    grey8, _ = to_detector_grey(image)
    det = detector or _detector(board)
    ch_corners, ch_ids, m_corners, m_ids = det.detectBoard(grey8)
    h, w = grey8.shape
    n_markers = 0 if m_ids is None else int(np.asarray(m_ids).size)
    empty = BoardDetection(np.zeros(0, np.int32), np.zeros((0, 2)), np.zeros((0, 3)), n_markers, view,
                           size=(w, h))
    if m_ids is not None and n_markers:
        known = len(board.getIds())
        foreign = sorted({int(i) for i in np.asarray(m_ids).ravel() if i >= known})
        if len(foreign) >= 2:
            raise BoardMismatch(f"{where or 'the image'}{' ' + view if view else ''}: markers {foreign[:6]} are "
                                f"not on the declared board ({board_spec_text(board)}, ids 0–{known - 1}): "
                                "the board filmed is another; correct the board description in the session "
                                "(calibration.boards[].board) or re-film with the declared board")
    if (ch_ids is None or np.asarray(ch_ids).size == 0) and n_markers >= MISMATCH_MARKERS:
        raise BoardMismatch(f"{where or 'the image'}{' ' + view if view else ''}: {n_markers} markers of the declared "
                            f"dictionary are seen but not where the declared board ({board_spec_text(board)}) has "
                            "them, so no chessboard corner: the board filmed has another size or layout; correct "
                            "the board description in the session or re-film with the declared board")
    if ch_ids is None or np.asarray(ch_ids).size == 0:
        empty.note = "no board" if n_markers == 0 else f"{n_markers} markers but no chessboard corner"
        return empty
    ids = np.asarray(ch_ids).reshape(-1).astype(np.int32)
    pts = np.asarray(ch_corners, dtype=np.float32).reshape(-1, 1, 2)
    image_points = pts.reshape(-1, 2).astype(np.float64)
    object_points = np.asarray(board.getChessboardCorners(), dtype=np.float64).reshape(-1, 3)[ids]
    spacing_px = _spacing_px(object_points, image_points, board.getSquareLength())
    if ids.size >= 6 and _spread(object_points):
        H, _ = cv2.findHomography(object_points[:, :2], image_points, 0)
        if H is not None:
            proj = cv2.perspectiveTransform(object_points[:, :2].reshape(-1, 1, 2), H).reshape(-1, 2)
            rms = float(np.sqrt(np.mean(np.sum((proj - image_points) ** 2, axis=1))))
            if rms > LAYOUT_RMS_SQUARES * spacing_px:
                raise BoardMismatch(f"{where or 'the image'}{' ' + view if view else ''}: the corners found do not "
                                    f"lie on the declared board's grid ({board_spec_text(board)}; homography RMS "
                                    f"{rms:.1f} px): the board filmed has another size or layout; correct the "
                                    "board description in the session or re-film with the declared board")
    dropped = 0
    if row_purity is not None:
        # a corner whose neighbourhood has rows of a neighbouring flash's light is a double exposure
        pur = np.asarray(row_purity, dtype=np.float64).ravel()
        reach = max(2, int(np.ceil(spacing_px / 4.0)))
        rows = np.clip(np.rint(image_points[:, 1]).astype(int), 0, pur.size - 1)
        keep = np.array([pur[max(0, r - reach):r + reach + 1].min() >= MIN_PURITY for r in rows])
        dropped = int((~keep).sum())
        ids, image_points, object_points = ids[keep], image_points[keep], object_points[keep]
    d = BoardDetection(ids, image_points, object_points, n_markers, view, size=(w, h),
                       extra={"split_rows_dropped": dropped} if dropped else {})
    if not d.ok:
        d.note = f"only {d.n} corners (< {MIN_CORNERS})"
    return d
