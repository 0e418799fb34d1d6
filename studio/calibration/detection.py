"""Finding a colour chart in an image: OpenCV's ``mcc`` detector, checked and oriented against
the chart's known patches, or the supervisor's four clicked corners.

OpenCV's Macbeth chart detector (``cv2.mcc``, opencv_contrib's "Macbeth Chart module",
https://docs.opencv.org/4.x/dd/d19/group__mcc.html; OpenCV 5.x API as in
``../shared/notes/environment.md``) finds the 4 × 6 Classic and the 10 × 14 Digital SG grid and returns each
patch's quadrilateral. Its idea of the chart's orientation comes from comparing colours with
*its* reference values — which for an SG-like chart with other patches (``studio.core.charts``)
is meaningless, and can be 180° off even for the Classic. So the patch quads are used for
geometry only:

1. the patch centres are assigned to grid cells (through mcc's box; the placements one cell
   off are kept as candidates, for mcc shifts its grid when the frame crops the chart),
2. a homography chart mm → image px is fitted to all centres by least squares (more accurate
   than the four box corners, and it averages lens distortion over the chart),
3. of the two orientations a printed chart can show (0° and 180°: a mirrored one is rejected by
   the sign of the homography's Jacobian), the one whose patches agree best with the chart's
   known spectra wins. "Agree" is the rank (Spearman) correlation, per channel, of the sampled
   patch codes with the patch values a generic camera (the Nikon 5100 of colour-science)
   would record under a generic white LED: ranks do not care about the unknown tone curve,
   exposure or white balance, and a 180° turn or another chart scrambles them;
4. the corners are refined to sub-pixel by aligning a template of the chart with the image
   (:mod:`studio.calibration.refine`; mcc alone is 1–7 px off on 320 × 240 frames).

A low best score means the image holds another chart than asked (:class:`WrongChart`; the
other chart types are tried to say which), no detection or a poor mcc cost means
:class:`ChartNotFound` — in both cases the supervisor clicks the four corners in the
calibration review and :func:`detection_from_corners` makes the same :class:`ChartDetection`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from studio.calibration.errors import ChartNotFound, WrongChart
from studio.calibration.geometry import grid_corners_mm, homography_mm_to_px, patch_sample_points, project_mm
from studio.calibration.refine import refine_corners
from studio.calibration.sampling import sample_patches
from studio.core.charts import CHART_NAMES, Chart, chart as get_chart

__all__ = ["ChartDetection", "detect_chart", "detection_from_corners", "orientation_score",
           "MCC_TYPES", "MAX_COST", "MIN_SCORE"]

#: chart name → OpenCV mcc chart type
MCC_TYPES = {"colorchecker24": "MCC24", "sg140": "SG140"}
#: largest acceptable mcc cost per chart (measured on the virtual rig's decoded frames: true
#: Classic detections 0.004–0.007 (multispectral 0.025), SG 0.040–0.063 (multispectral 0.091); a
#: Classic "found" inside an SG 0.055–0.09 — which the patch check rejects anyway)
MAX_COST = {"colorchecker24": 0.05, "sg140": 0.12}
#: smallest acceptable mean rank correlation of the patches with the chart's spectra
MIN_SCORE = 0.8


@dataclass
class ChartDetection:
    """Where a chart's patch grid is in one image.

    ``corners``: (4, 2) float image px (x right, y down) of the patch grid's outer corners —
    the rectangle enclosing all patches — in the order top-left, top-right, bottom-right,
    bottom-left *of the chart as printed* (so patch 0 is always at the first corner).
    ``method``: "mcc" (detected) or "manual" (clicked). ``cost``: mcc's cost (None for manual).
    ``image_size``: (width, height) px of the image it belongs to. ``score``: the orientation
    check's mean rank correlation (None if not checked). ``fit_rms_px``: RMS distance of mcc's
    patch centres from the fitted homography (None for manual). ``camera``: camera id if known.
    """

    chart: str
    corners: np.ndarray
    method: str
    cost: float | None
    image_size: tuple[int, int]
    score: float | None = None
    fit_rms_px: float | None = None
    camera: str | None = None
    ecc: float | None = None

    def homography(self) -> np.ndarray:
        """(3, 3) chart mm → image px."""
        return homography_mm_to_px(get_chart(self.chart), self.corners)

    def to_dict(self) -> dict:
        """JSON-safe dict (floats and lists only)."""
        opt = lambda v: None if v is None else float(v)  # noqa: E731
        return {"chart": self.chart, "corners": np.asarray(self.corners, float).tolist(), "method": self.method,
                "cost": opt(self.cost), "image_size": [int(self.image_size[0]), int(self.image_size[1])],
                "score": opt(self.score), "fit_rms_px": opt(self.fit_rms_px), "camera": self.camera,
                "ecc": opt(self.ecc),
                "corner_order": "TL, TR, BR, BL of the patch grid as printed; image px"}

    @classmethod
    def from_dict(cls, d: dict) -> "ChartDetection":
        opt = lambda v: None if v is None else float(v)  # noqa: E731
        corners = np.asarray(d["corners"], dtype=np.float64)
        if corners.shape != (4, 2) or not np.all(np.isfinite(corners)):
            raise ValueError(f"a chart detection's corners are 4 × 2 finite numbers, got {d['corners']!r}")
        if d["method"] not in ("mcc", "manual"):
            raise ValueError(f"detection method must be 'mcc' or 'manual', got {d['method']!r}")
        return cls(d["chart"], corners, d["method"], opt(d.get("cost")), tuple(int(v) for v in d["image_size"]),
                   opt(d.get("score")), opt(d.get("fit_rms_px")), d.get("camera"), opt(d.get("ecc")))


def _check_chart_name(name: str) -> Chart:
    if name not in MCC_TYPES:
        raise ValueError(f"unknown chart {name!r}; known: {', '.join(CHART_NAMES)}")
    return get_chart(name)


def detection_from_corners(corners, chart_name: str, image_size: tuple[int, int], *,
                           camera: str | None = None, refine_on: np.ndarray | None = None) -> ChartDetection:
    """The detection of four clicked corners (4, 2) px: TL, TR, BR, BL of the patch grid as printed.

    ``refine_on``: the image the corners were clicked on; when given, the clicks are refined to
    sub-pixel (:func:`studio.calibration.refine.refine_corners`) if the refinement converges
    near them, else kept as clicked.

    Checks that the four points make a convex quadrilateral of some size, in clockwise order on
    screen (a mirrored order would swap the patches); raises :class:`ValueError` saying what is
    wrong otherwise.
    """
    _check_chart_name(chart_name)
    c = np.asarray(corners, dtype=np.float64)
    if c.shape != (4, 2) or not np.all(np.isfinite(c)):
        raise ValueError(f"four corners (x, y) are needed, got shape {c.shape}")
    edges = np.roll(c, -1, axis=0) - c
    cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    if np.all(cross < 0):
        raise ValueError("the corners go anticlockwise on screen: give them as top-left, top-right, "
                         "bottom-right, bottom-left of the chart as printed")
    if not np.all(cross > 0):
        raise ValueError("the four corners do not make a convex quadrilateral (two were swapped?)")
    if np.min(np.linalg.norm(edges, axis=1)) < 8:
        raise ValueError("two corners are less than 8 px apart: the chart is too small to sample")
    d = ChartDetection(chart_name, c, "manual", None, (int(image_size[0]), int(image_size[1])), camera=camera)
    return _refined(refine_on, d) if refine_on is not None else d


def _float_image(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    return img.astype(np.float32) / 255.0 if img.dtype == np.uint8 else img.astype(np.float32)


def _refined(image: np.ndarray, d: ChartDetection, expected: np.ndarray | None = None) -> ChartDetection:
    """``d`` with its corners refined on ``image``; unchanged if the refinement fails or its
    patches agree less with the chart than before (ECC locked onto a shifted grid)."""
    chart = get_chart(d.chart)
    img = _float_image(image)
    s = sample_patches(img, d, chart, saturated=np.inf, clip=np.inf, dark=-np.inf)
    grey = np.where(s.ok, np.nan_to_num(s.mean).mean(axis=1), np.nan)
    r = refine_corners(img, d.corners, chart, grey)
    if r is None:
        return d
    exp = _expected_values(chart, 1 if img.ndim == 2 else img.shape[2]) if expected is None else expected
    new = ChartDetection(d.chart, r[0], d.method, d.cost, d.image_size, _score(img, r[0], chart, exp),
                         d.fit_rms_px, d.camera, r[1])
    before = d.score if d.score is not None else _score(img, d.corners, chart, exp)
    return new if new.score >= before - 0.02 else d


def _to_bgr8(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"an image is (H, W, 3) RGB or (H, W) grey, got shape {np.shape(image)}")
    return np.ascontiguousarray(img[..., ::-1])


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x, kind="stable")] = np.arange(len(x))
    return r


@lru_cache(maxsize=None)
def _generic_weights(channels: int) -> np.ndarray:
    """(33, C) spectral weights of a generic camera (C = 3) or a flat mono one (C = 1) under white LED."""
    from studio.core import library

    light = library.illuminant()
    if channels == 3:
        return library.camera_response() * light[:, None]
    return light[:, None]


def _expected_values(chart: Chart, channels: int) -> np.ndarray:
    """(P, C) relative patch values a generic camera would record (C = 3) or a flat mono one (C = 1)."""
    return chart.spectra @ _generic_weights(3 if channels == 3 else 1)


def _quick_patch_values(image: np.ndarray, corners: np.ndarray, chart: Chart) -> tuple[np.ndarray, np.ndarray]:
    """(P, C) mean of 3 × 3 bilinear samples in each patch's middle 40 %, and (P,) all inside.

    For scoring the many candidate placements fast (one vectorised remap instead of a mask per
    patch); the measurement itself uses :func:`~studio.calibration.sampling.sample_patches`.
    """
    img = image if image.ndim == 3 else image[..., None]
    h, w = img.shape[:2]
    pts_mm = patch_sample_points(chart, 0.4, chart.patch_mm * 0.2)             # (P, 9, 2)
    px = project_mm(homography_mm_to_px(chart, corners), pts_mm.reshape(-1, 2)).astype(np.float32)
    inside = ((px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1))
    vals = cv2.remap(np.ascontiguousarray(img, dtype=np.float32), px[:, 0].reshape(-1, 1), px[:, 1].reshape(-1, 1),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(len(pts_mm), -1, img.shape[2])
    return vals.mean(axis=1), inside.reshape(len(pts_mm), -1).all(axis=1)


def _score(image: np.ndarray, corners: np.ndarray, chart: Chart, expected: np.ndarray) -> float:
    values, usable = _quick_patch_values(image, corners, chart)
    return orientation_score(values, expected, usable)


def orientation_score(values: np.ndarray, expected: np.ndarray, usable: np.ndarray) -> float:
    """Mean over channels of the Spearman correlation of sampled (P, C) and expected (P, C) values."""
    v, e = np.asarray(values)[usable], np.asarray(expected)[usable]
    if len(v) < 4:
        return -1.0
    scores = [np.corrcoef(_ranks(v[:, c]), _ranks(e[:, c]))[0, 1] for c in range(v.shape[1])]
    return float(np.nanmean(scores))


def _grid_labels(centres: np.ndarray, box: np.ndarray, chart: Chart) -> tuple[np.ndarray, np.ndarray] | None:
    """Grid (row, col) of each mcc patch centre (N, 2), in mcc's own orientation; None if ambiguous."""
    unit = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    Hb = cv2.getPerspectiveTransform(box.astype(np.float32), unit)
    uv = project_mm(Hb, centres)
    along_u = np.linalg.norm(box[1] - box[0]) + np.linalg.norm(box[2] - box[3])
    along_v = np.linalg.norm(box[3] - box[0]) + np.linalg.norm(box[2] - box[1])
    n_u, n_v = (chart.cols, chart.rows) if along_u >= along_v else (chart.rows, chart.cols)
    span = uv.max(axis=0) - uv.min(axis=0)
    if np.any(span <= 0):
        return None
    iu = np.rint((uv[:, 0] - uv[:, 0].min()) / span[0] * (n_u - 1)).astype(int)
    iv = np.rint((uv[:, 1] - uv[:, 1].min()) / span[1] * (n_v - 1)).astype(int)
    if len(set(zip(iu.tolist(), iv.tolist()))) != chart.rows * chart.cols:
        return None  # two centres in one cell: not a clean grid
    return (iv, iu) if along_u >= along_v else (iu, iv)


def _candidates(checker, chart: Chart):
    """(corners, fit rms) of one mcc checker in its two proper orientations (0°, 180°), each as
    found and shifted by one cell in every direction."""
    quads = np.asarray(checker.getColorCharts(), dtype=np.float64).reshape(-1, 4, 2)
    if len(quads) != chart.rows * chart.cols:
        return []
    centres = quads.mean(axis=1)
    labels = _grid_labels(centres, np.asarray(checker.getBox(), dtype=np.float64).reshape(4, 2), chart)
    if labels is None:
        return []
    row, col = labels
    mm = chart.patch_centres_mm()
    out = []
    for r, c in ((row, col), (chart.rows - 1 - row, chart.cols - 1 - col),
                 (row, chart.cols - 1 - col), (chart.rows - 1 - row, col)):
        src = mm[r * chart.cols + c]
        H, _ = cv2.findHomography(src, centres, 0)
        if H is None:
            continue
        o, ex, ey = project_mm(H, np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
        dx, dy = ex - o, ey - o
        if dx[0] * dy[1] - dx[1] * dy[0] >= 0:
            continue  # mirrored: chart y (up) must turn clockwise from chart x on screen
        rms = float(np.sqrt(np.mean(np.sum((project_mm(H, src) - centres) ** 2, axis=1))))
        # mcc can place its grid one cell off when the frame crops the chart (seen on the SG in
        # the virtual rig's cam5): the neighbouring placements are candidates too, and the
        # patch check picks the one that matches the chart
        for di, dj in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            shift = np.array([dj * chart.pitch_mm, di * chart.pitch_mm])
            out.append((project_mm(H, grid_corners_mm(chart) + shift), rms))
    return out


def _mcc_checkers(bgr: np.ndarray, chart_name: str, n: int):
    det = cv2.mcc.CCheckerDetector_create()
    det.setUseDnnModel(False)
    det.setColorChartType(getattr(cv2.mcc, MCC_TYPES[chart_name]))
    if not det.process(bgr, n):
        return []
    return sorted(det.getListColorChecker(), key=lambda c: c.getCost())


#: images whose longer side is at most this are also searched at 2× (mcc's contour filters drop
#: patches of less than ≈ 10 px: the 160 × 120 multispectral SG is found only when upscaled)
UPSCALE_BELOW_PX = 1000


def _best(image: np.ndarray, chart: Chart, camera: str | None, expected: np.ndarray | None,
          max_cost: float) -> tuple[ChartDetection | None, str]:
    """The best-scoring oriented detection (or None) and, when None, why."""
    img = np.asarray(image)
    values_img = _float_image(img)
    n_ch = 1 if values_img.ndim == 2 else values_img.shape[2]
    if expected is None:
        exp = _expected_values(chart, n_ch)
    else:
        exp = np.asarray(expected, float).reshape(len(chart.spectra), -1)
    size = (int(img.shape[1]), int(img.shape[0]))
    bgr = _to_bgr8(img)
    best, why = None, "the detector found no chart"
    scales = (1, 2) if max(size) <= UPSCALE_BELOW_PX else (1,)
    for scale in scales:
        view = bgr if scale == 1 else cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)
        for checker in _mcc_checkers(view, chart.name, 2):
            cost = float(checker.getCost())
            if cost > max_cost:
                why = f"detection cost {cost:.3f} above {max_cost:.3f}"
                continue
            for corners, rms in _candidates(checker, chart):
                # pixel centres: x_small = (x_big + 0.5) / scale − 0.5
                corners = (corners + 0.5) / scale - 0.5
                score = _score(values_img, corners, chart, exp)
                if best is None or score > best.score:
                    best = ChartDetection(chart.name, corners, "mcc", cost, size, score, rms / scale, camera)
            if best is None:
                why = "the detected patches do not form the chart's grid"
        if best is not None and best.score >= MIN_SCORE:
            break
    return best, why


def detect_chart(image: np.ndarray, chart_name: str, *, camera: str | None = None, max_cost: float | None = None,
                 min_score: float = MIN_SCORE, expected: np.ndarray | None = None,
                 check_others: bool = True) -> ChartDetection:
    """Detect chart ``chart_name`` ("colorchecker24" | "sg140") in ``image``.

    ``image``: (H, W, 3) RGB or (H, W) grey, uint8 or float in [0, 1] (code values; for a
    multispectral image any relative scale brought to [0, 1]). ``expected``: (P, C) relative
    patch values to check the orientation against (default: a generic camera, see the module
    docstring). ``max_cost``: the largest mcc cost accepted (default :data:`MAX_COST`).

    Returns a :class:`ChartDetection` whose corners follow the chart as printed. Raises
    :class:`ChartNotFound` (no detection, poor cost) or :class:`WrongChart` (the patches do not
    match ``chart_name``; with ``check_others`` the other charts are tried to name the one shown).
    """
    chart = _check_chart_name(chart_name)
    limit = MAX_COST[chart_name] if max_cost is None else float(max_cost)
    best, why = _best(image, chart, camera, expected, limit)
    if best is not None and best.score >= min_score:
        exp = None if expected is None else np.asarray(expected, float).reshape(len(chart.spectra), -1)
        return _refined(image, best, exp)
    found = None
    if check_others and expected is None:
        for other in MCC_TYPES:
            if other == chart_name:
                continue
            alt, _ = _best(image, get_chart(other), camera, None, MAX_COST[other])
            if alt is not None and alt.score >= min_score:
                found = other
                break
    if found is not None:
        raise WrongChart(camera, chart_name, found, f"{other} detected with patch agreement {alt.score:.2f}")
    if best is not None:
        raise WrongChart(camera, chart_name, None, f"best patch agreement {best.score:.2f} < {min_score:.2f}")
    raise ChartNotFound(camera, chart_name, why)
