"""Lit/dark edges of a recording's frames, found from per-row brightness with sub-row precision.

Every strobed recording starts and ends dark (:mod:`studio.synth.rig_script`): dark frames, the
sync marks (single flashes), the strobe (every row of every frame integrates exactly one flash,
so those frames are evenly lit), the closing marks, dark frames. A flash whose centre falls at
the boundary of row ``c`` between frames ``k − 1`` and ``k`` lights the rows below ``c`` of frame
``k − 1`` and the rows above ``c`` of frame ``k`` (with a ramp of ``w/τ`` rows, :mod:`studio.sync.
ramp`). What the frames show, in rows that see any light:

* a **pair** — a sync mark (or any flash with darkness around it): frame ``k − 1`` dark above and
  lit below, frame ``k`` lit above and dark below, at the same row. Its ramp is measured as the
  ratio ``a = P_{k−1} / (P_{k−1} + P_k)`` of the two frames' dark-subtracted rows: the two parts of
  one flash, so the scene cancels, and ``a = ½`` exactly where the parts are equal *whatever the
  tone curve* (a monotone curve maps equal linear values to equal codes) — the centre is free of
  tone-curve error.
* a **rise** — the strobe's first flash: frame ``k − 1`` dark above, lit below; frame ``k`` is lit
  in every row (the first flash's rest above, the second flash below). Measured against the fully
  lit frame ``k`` as reference: ``P_{k−1} / P_k``.
* a **fall** — the strobe's last flash: frame ``k`` lit above, dark below (reference frame ``k − 1``).

A flash that falls in a camera's vertical blanking (the ≈ 15 % of the frame time no row starts
or ends its exposure) lights one whole frame and gives no edge; it is kept as a **blank** frame.

Every edge is reported with its **boundary frame** ``k`` (the later of the two frames the flash
is split between) and its sub-row centre: the flash's centre time is the exposure boundary of
that row, ``start + k·T + row·τ`` (:mod:`studio.sync.fit`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.ndimage import median_filter

from studio.sync.profiles import RowProfiles
from studio.sync.ramp import RampFit, fit_ramp

__all__ = ["Edge", "EdgeScan", "scan_edges", "refit_edges", "MIN_CONTRAST", "DARK_LEVEL"]

#: a row takes part when its brightest and darkest frames differ by this much linear light
#: (≈ 2 code values of a dark BT.709 row): rows that are black in every frame carry no edge
MIN_CONTRAST = 0.002
#: below this mean linear level a recording without edges counts as dark (strobe off), above as
#: steadily lit
DARK_LEVEL = 0.02
#: a frame is dark / fully lit when this share of its voting rows is below ¼ / above ¾ of the
#: row's lit level
CLASS_SHARE = 0.97
#: shortest run of rows (voting rows) that counts as lit or dark within a frame
MIN_RUN = 3


@dataclass
class Edge:
    """One measured edge: ``kind`` "pair" | "rise" | "fall"; ``frame`` the boundary frame (file
    index); ``row`` sub-row centre, ``sigma`` its standard error (rows), ``width`` the ramp width
    (rows; fitted on the first pass), ``rms`` the fit's residual RMS (fraction of the flash)."""

    kind: str
    frame: int
    row: float
    sigma: float
    width: float
    rms: float
    rows_used: int = 0

    def to_dict(self) -> dict:
        return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> "Edge":
        return cls(**{k: d[k] for k in ("kind", "frame", "row", "sigma", "width", "rms", "rows_used") if k in d})


@dataclass
class EdgeScan:
    """What one video's frames show (module docstring).

    ``dark`` / ``lit`` (rows,) the rows' dark and fully lit levels (linear), ``vote`` (rows,) the rows
    that see light; ``fraction`` (frames, rows) float32 share of a flash each row holds (NaN on
    rows that do not vote); ``classes`` (frames,) "d" dark, "f" fully lit, "p" partly lit;
    ``edges``; ``blank`` frames lit whole between dark frames; ``status`` "ok", "dark" (no light in
    any frame) or "steady" (lit without edges); ``level`` the mean linear level.
    """

    dark: np.ndarray
    lit: np.ndarray
    vote: np.ndarray
    fraction: np.ndarray
    classes: str
    edges: list[Edge] = field(default_factory=list)
    blank: list[int] = field(default_factory=list)
    status: str = "ok"
    level: float = 0.0
    rows: np.ndarray | None = None   # (frames, rows) the row levels scanned (linear)


def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """(start, stop, value) runs of a boolean sequence."""
    n = mask.size
    if n == 0:
        return []
    change = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    bounds = np.concatenate([[0], change, [n]])
    return [(int(a), int(b), bool(mask[a])) for a, b in zip(bounds[:-1], bounds[1:])]


def _best_split(lit: np.ndarray) -> tuple[int, bool, float]:
    """The single lit/dark split that best explains a frame's rows (module docstring: with sync
    marks at least 2.5 periods from any other flash a frame holds at most one edge).

    ``lit`` (n,) bool per voting row, top to bottom. Returns (index of the first row below the
    split, rising, agreement): rising = dark above, lit below; agreement = share of rows the split
    classifies right."""
    n = lit.size
    above_lit = np.concatenate([[0], np.cumsum(lit)])          # lit rows among the first i
    below_lit = above_lit[-1] - above_lit                       # lit rows from i on
    i = np.arange(n + 1)
    rise_err = above_lit + (n - i - below_lit)                  # lit above + dark below
    fall_err = (i - above_lit) + below_lit                      # dark above + lit below
    ir, jf = int(np.argmin(rise_err[1:-1])) + 1, int(np.argmin(fall_err[1:-1])) + 1
    if rise_err[ir] <= fall_err[jf]:
        return ir, True, 1.0 - rise_err[ir] / n
    return jf, False, 1.0 - fall_err[jf] / n


def _crossing(q: np.ndarray, rows: np.ndarray, i: int) -> float:
    """Row where a frame's fraction (smoothed) crosses ½ nearest to the split before index i."""
    f = median_filter(q, size=5, mode="nearest")
    lo, hi = max(i - 1, 0), min(i, q.size - 1)
    f0, f1 = f[lo], f[hi]
    t = 0.5 if f1 == f0 else float(np.clip((0.5 - f0) / (f1 - f0), 0.0, 1.0))
    return float(rows[lo] + t * (rows[hi] - rows[lo]))


def scan_edges(profiles: RowProfiles, width_rows: float, width_range: tuple[float, float] | None = None) -> EdgeScan:
    """Find every lit/dark edge of a video's frames and fit its ramp (width free: first pass).

    ``width_rows``: the expected ramp width ``w/τ`` (rows), to size the fit windows;
    ``width_range``: the widths (rows) a flash's ramp can have (default ½× … 2.5× the expected):
    a fitted ramp outside it is not a flash (a moving object's silhouette is sharp).
    """
    p = profiles.rows.astype(np.float64)
    n, h = p.shape
    level = float(p.mean())
    lo, hi = p.min(axis=0), p.max(axis=0)
    vote = (hi - lo) >= MIN_CONTRAST
    if vote.any():
        # rows need a contrast comparable to the recording's: a row that only flickers with noise
        # next to rows that see the flashes would add noise, not edges
        vote &= (hi - lo) >= 0.05 * np.percentile((hi - lo)[vote], 90)
    empty = np.full((n, h), np.nan, np.float32)
    if vote.sum() < 2 * MIN_RUN or n < 2:
        return EdgeScan(lo, hi, vote, empty, "d" * n, status="dark" if level < DARK_LEVEL else "steady", level=level)
    # dark frames: every voting row near its darkest value (the dark level is the same whatever
    # the scene: black level and pedestal, no light)
    thr = np.maximum(MIN_CONTRAST, 0.1 * (hi - lo))
    dark_share = ((p[:, vote] - lo[vote]) < thr[vote]).mean(axis=1)
    dark_frames = np.flatnonzero(dark_share >= CLASS_SHARE)
    dark = np.median(p[dark_frames], axis=0) if dark_frames.size else lo
    # the light a row can see in frame k: the brightest of frames k−1, k, k+1 (a flash's two parts
    # and the strobe's neighbours are all there), so a moving scene does not look like an edge
    pad = np.concatenate([p[:1], p, p[-1:]])
    content = np.maximum(np.maximum(pad[:-2], pad[1:-1]), pad[2:]) - dark
    frac = np.full((n, h), np.nan, np.float32)
    informative = vote[None, :] & (content >= np.maximum(MIN_CONTRAST, 0.05 * (hi - dark))[None, :])
    with np.errstate(invalid="ignore", divide="ignore"):
        frac[informative] = ((p - dark) / content)[informative]
    classes = []
    for k in range(n):
        q = frac[k][informative[k]]
        if k in set(dark_frames.tolist()) or q.size == 0 or (q < 0.25).mean() >= CLASS_SHARE:
            classes.append("d")
        elif (q > 0.75).mean() >= CLASS_SHARE:
            classes.append("f")
        else:
            classes.append("p")
    classes_s = "".join(classes)
    if not dark_frames.size and "p" not in classes_s:
        # every frame lit alike: steady light, or a strobe running through the whole recording
        return EdgeScan(dark, hi, vote, frac, classes_s, status="dark" if level < DARK_LEVEL else "steady",
                        level=level)
    full = [k for k, c in enumerate(classes_s) if c == "f"]
    lit = np.median(p[full], axis=0) if full else hi
    scan = EdgeScan(dark, lit, vote, frac, classes_s, level=level, rows=profiles.rows)
    for k in full:
        if (k == 0 or classes_s[k - 1] == "d") and (k == n - 1 or classes_s[k + 1] == "d"):
            scan.blank.append(k)   # a flash in the blanking: one whole lit frame between dark ones

    # one candidate edge per partly lit frame
    cands: dict[int, tuple[float, bool]] = {}
    for k in range(n):
        if classes_s[k] != "p":
            continue
        rows = np.flatnonzero(informative[k])
        if rows.size < 2 * MIN_RUN:
            continue
        q = frac[k, rows].astype(np.float64)
        i, rising, agree = _best_split(q > 0.5)
        if agree < 0.9 or min(i, rows.size - i) < MIN_RUN:
            continue
        cands[k] = (_crossing(q, rows, i), rising)
    wmin, wmax = width_range or (0.5 * width_rows, 2.5 * width_rows)
    pair_tol = 0.6 * width_rows + 3
    taken: set[int] = set()
    for k in sorted(cands):
        y0, rising = cands[k]
        if k in taken:
            continue
        nxt = cands.get(k + 1)
        if rising and nxt is not None and not nxt[1] and abs(nxt[0] - y0) < pair_tol:
            taken.add(k + 1)
            e = _fit_pair(p, dark, vote, k, 0.5 * (y0 + nxt[0]), width_rows)
        else:
            e = _fit_step(p, dark, lit, vote, classes_s, k, y0, width_rows, rising=rising)
        if e is not None and wmin <= e.width <= wmax:
            scan.edges.append(e)
    scan.edges.sort(key=lambda e: (e.frame, e.row))
    return scan


def _window(vote: np.ndarray, centre: float, width: float) -> np.ndarray:
    h = vote.size
    half = 0.5 * width + max(4.0, 0.35 * width)
    a, b = max(int(np.floor(centre - half)), 0), min(int(np.ceil(centre + half)), h - 1)
    y = np.arange(a, b + 1)
    return y[vote[y]]


def _edge(kind: str, frame: int, fit: RampFit) -> Edge | None:
    if not fit.ok:
        return None
    return Edge(kind, frame, fit.centre, fit.sigma, fit.width, fit.rms, fit.rows)


def _fit_pair(p, dark, vote, k, y0, width, fit_width=True) -> Edge | None:
    """Ramp of a flash split between frames k and k+1 with darkness around it (the ratio)."""
    y = _window(vote, y0, width)
    a = np.maximum(p[k, y] - dark[y], 0.0)
    b = np.maximum(p[k + 1, y] - dark[y], 0.0)
    s = a + b
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(s > 0, a / s, np.nan)
    fit = fit_ramp(y, r, s * s, y0, width, rising=True, fit_width=fit_width)
    return _edge("pair", k + 1, fit)


def _fit_step(p, dark, lit, vote, classes, k, y0, width, rising, fit_width=True) -> Edge | None:
    """Ramp of the strobe's first (rising, in frame k) or last (falling, in frame k) flash, against
    the neighbouring fully lit frame (the flash's other part plus its neighbour: one whole flash)."""
    j = k + 1 if rising else k - 1
    ref = p[j] if 0 <= j < p.shape[0] and classes[j] == "f" else lit
    y = _window(vote, y0, width)
    num = p[k, y] - dark[y]
    den = ref[y] - dark[y]
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(den > 0, num / den, np.nan)
    fit = fit_ramp(y, v, np.maximum(den, 0.0) ** 2, y0, width, rising=rising, fit_width=fit_width)
    return _edge("rise" if rising else "fall", k + 1 if rising else k, fit)


def refit_edges(profiles: RowProfiles, scan: EdgeScan, width_rows: float) -> list[Edge]:
    """Refit every edge of ``scan`` with the ramp width held at ``width_rows`` (the second pass, once
    the readout is known: the brief's "linear ramp of known width")."""
    p = profiles.rows.astype(np.float64)
    out = []
    for e in scan.edges:
        if e.kind == "pair":
            new = _fit_pair(p, scan.dark, scan.vote, e.frame - 1, e.row, width_rows, fit_width=False)
        else:
            k = e.frame - 1 if e.kind == "rise" else e.frame
            new = _fit_step(p, scan.dark, scan.lit, scan.vote, scan.classes, k, e.row, width_rows,
                            rising=e.kind == "rise", fit_width=False)
        if new is not None:
            new.width = width_rows
            out.append(new)
    return out
