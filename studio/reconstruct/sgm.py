"""Census-cost semi-global matching with per-pixel disparity bands (numba kernels).

* **Cost**: the census transform (Zabih & Woodfill 1994, "Non-parametric local transforms for
  computing visual correspondence", ECCV) of a 9 × 7 window — a bit per neighbour, set when the
  neighbour is brighter than the centre — compared by Hamming distance. It depends only on the
  order of intensities within the window, so it is blind to the gain, offset and any monotone
  tone difference between the clear and the filtered view (Hirschmüller & Scharstein 2009,
  "Evaluation of stereo matching costs on images with radiometric differences", PAMI 31:1582,
  found census the most robust cost under such differences).
* **Aggregation**: semi-global matching (Hirschmüller 2008, "Stereo processing by semiglobal
  matching and mutual information", PAMI 30:328), 8 paths, penalties P1 (±1 px) and P2 (jumps).
* **Disparity bands** (after tSGM, Rothermel et al. 2012, "SURE: photogrammetric surface
  reconstruction from imagery", LC3D workshop): every pixel searches only ``2r + 1`` disparities
  around its own centre ``c(p)`` — from a coarser pyramid level or from the previous flash — so
  the full-resolution volume is a few disparities deep. Along a path, the neighbour's band is
  looked up at the same *disparity* (not the same index); disparities outside its band only see
  the jump term.

Disparity convention: ``d = x_left − x_right`` in rectified pixels; volumes are (H, W, 2r + 1)
with index ``j`` ↔ disparity ``c(p) − r + j``.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

__all__ = ["census", "band_costs", "band_costs_zncc", "aggregate", "select", "CENSUS_BITS", "INVALID_COST", "NO_DISPARITY"]

CENSUS_WX, CENSUS_WY = 9, 7
CENSUS_BITS = CENSUS_WX * CENSUS_WY - 1
#: cost of a disparity whose right pixel is outside the right view (neutral: about what two
#: unrelated census codes differ by, so such disparities neither win nor bias the aggregation)
INVALID_COST = CENSUS_BITS // 2
#: right-view disparity where no left pixel's band reaches a right pixel
NO_DISPARITY = -(1 << 20)


@numba.njit(cache=True, parallel=True, nogil=True)
def _census(img, valid, out, out_valid):
    h, w = img.shape
    ry, rx = CENSUS_WY // 2, CENSUS_WX // 2
    for y in numba.prange(h):
        for x in range(w):
            if y < ry or y >= h - ry or x < rx or x >= w - rx:
                out[y, x] = 0
                out_valid[y, x] = False
                continue
            c = img[y, x]
            code = np.uint64(0)
            ok = valid[y, x]
            for dy in range(-ry, ry + 1):
                for dx in range(-rx, rx + 1):
                    if dy == 0 and dx == 0:
                        continue
                    code = code << np.uint64(1)
                    if img[y + dy, x + dx] > c:
                        code = code | np.uint64(1)
            out[y, x] = code
            out_valid[y, x] = ok


def census(image: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Census codes (H, W) uint64 of a float image (9 × 7 window, 62 bits) and their validity
    (H, W) bool (``valid`` at the centre and the whole window inside the image)."""
    img = np.ascontiguousarray(image, dtype=np.float32)
    out = np.empty(img.shape, np.uint64)
    ok = np.empty(img.shape, np.bool_)
    _census(img, np.ascontiguousarray(valid, dtype=np.bool_), out, ok)
    return out, ok


@numba.njit(cache=True, inline="always")
def _popcount(v):
    # SWAR popcount of a uint64
    v = v - ((v >> np.uint64(1)) & np.uint64(0x5555555555555555))
    v = (v & np.uint64(0x3333333333333333)) + ((v >> np.uint64(2)) & np.uint64(0x3333333333333333))
    v = (v + (v >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return int((v * np.uint64(0x0101010101010101)) >> np.uint64(56))


@numba.njit(cache=True, parallel=True, nogil=True)
def _band_costs(cl, vl, cr, vr, centre, r, win, out):
    h, w = cl.shape
    nd = 2 * r + 1
    for y in numba.prange(h):
        for x in range(w):
            c0 = centre[y, x] - r
            left_ok = vl[y, x]
            for j in range(nd):
                d = c0 + j
                xr = x - d
                if not (left_ok and 0 <= xr < w and vr[y, xr]):
                    out[y, x, j] = INVALID_COST
                    continue
                # mean Hamming distance over the (2·win + 1)² window at this disparity
                total = 0
                n = 0
                for yy in range(max(y - win, 0), min(y + win + 1, h)):
                    for xx in range(max(x - win, 0), min(x + win + 1, w)):
                        xq = xx - d
                        if 0 <= xq < w and vl[yy, xx] and vr[yy, xq]:
                            total += _popcount(cl[yy, xx] ^ cr[yy, xq])
                            n += 1
                out[y, x, j] = (total + n // 2) // n


def band_costs(census_left, valid_left, census_right, valid_right, centre: np.ndarray, r: int,
               window: int = 2) -> np.ndarray:
    """Hamming costs (H, W, 2r + 1) uint8 of every pixel's band (see the module docstring),
    averaged over a (2·window + 1)² neighbourhood at the same disparity (a box pre-aggregation:
    on noisy footage a single census comparison is too unreliable for SGM to work with)."""
    h, w = census_left.shape
    out = np.empty((h, w, 2 * int(r) + 1), np.uint8)
    _band_costs(census_left, valid_left, census_right, valid_right,
                np.ascontiguousarray(centre, dtype=np.int32), int(r), int(window), out)
    return out


@numba.njit(cache=True, parallel=True, nogil=True)
def _band_costs_zncc(left, vl, right, vr, mean_r, std_r, centre, r, win, scale, out):
    h, w = left.shape
    nd = 2 * r + 1
    for y in numba.prange(h):
        for x in range(w):
            c0 = centre[y, x] - r
            if not vl[y, x] or y < win or y >= h - win or x < win or x >= w - win:
                for j in range(nd):
                    out[y, x, j] = INVALID_COST
                continue
            # the left window's mean and spread
            sl = 0.0
            sll = 0.0
            for yy in range(y - win, y + win + 1):
                for xx in range(x - win, x + win + 1):
                    v = left[yy, xx]
                    sl += v
                    sll += v * v
            n = (2 * win + 1) ** 2
            ml = sl / n
            vl_ = sll / n - ml * ml
            sdl = np.sqrt(max(vl_, 0.0))
            for j in range(nd):
                d = c0 + j
                xr = x - d
                if xr < win or xr >= w - win or not vr[y, xr]:
                    out[y, x, j] = INVALID_COST
                    continue
                slr = 0.0
                for yy in range(y - win, y + win + 1):
                    for xx in range(x - win, x + win + 1):
                        slr += left[yy, xx] * right[yy, xx - d]
                cov = slr / n - ml * mean_r[y, xr]
                den = sdl * std_r[y, xr]
                z = cov / den if den > 1e-12 else 0.0
                c = int((1.0 - z) * scale + 0.5)
                out[y, x, j] = min(max(c, 0), 255)


def band_costs_zncc(left: np.ndarray, valid_left: np.ndarray, right: np.ndarray, valid_right: np.ndarray,
                    centre: np.ndarray, r: int, window: int = 4) -> np.ndarray:
    """Costs (H, W, 2r + 1) uint8 ``round((1 − ZNCC)·CENSUS_BITS/2)`` of (2·window + 1)² windows of
    two float images — the same scale as census costs, so the SGM penalties mean the same.

    Zero-mean normalised cross-correlation is invariant to a gain and offset per window and, under
    Gaussian noise, uses the intensities' magnitudes that census discards.
    """
    L = np.ascontiguousarray(left, dtype=np.float32)
    R = np.ascontiguousarray(right, dtype=np.float32)
    k = 2 * int(window) + 1
    mean_r = cv2.blur(R, (k, k), borderType=cv2.BORDER_REFLECT)
    var_r = cv2.blur(R * R, (k, k), borderType=cv2.BORDER_REFLECT) - mean_r * mean_r
    std_r = np.sqrt(np.maximum(var_r, 0.0)).astype(np.float32)
    h, w = L.shape
    out = np.empty((h, w, 2 * int(r) + 1), np.uint8)
    _band_costs_zncc(L, np.ascontiguousarray(valid_left, dtype=np.bool_), R,
                     np.ascontiguousarray(valid_right, dtype=np.bool_), mean_r, std_r,
                     np.ascontiguousarray(centre, dtype=np.int32), int(r), int(window), CENSUS_BITS / 2.0, out)
    return out


@numba.njit(cache=True, inline="always")
def _step(cost, prev, cprev, cp, r, p1, p2, out):
    """One SGM update of a pixel's band from its predecessor's (``prev``, centre ``cprev``)."""
    nd = 2 * r + 1
    mprev = prev[0]
    for k in range(1, nd):
        if prev[k] < mprev:
            mprev = prev[k]
    shift = cp - cprev
    jump = mprev + p2
    for j in range(nd):
        jq = j + shift
        best = jump
        if 0 <= jq < nd:
            v = prev[jq]
            if v < best:
                best = v
            if jq > 0:
                v = prev[jq - 1] + p1
                if v < best:
                    best = v
            if jq < nd - 1:
                v = prev[jq + 1] + p1
                if v < best:
                    best = v
        else:
            # the neighbour did not search this disparity; a ±1 step from its band edge still costs P1
            if jq == -1:
                v = prev[0] + p1
                if v < best:
                    best = v
            elif jq == nd:
                v = prev[nd - 1] + p1
                if v < best:
                    best = v
        out[j] = cost[j] + best - mprev


@numba.njit(cache=True, parallel=True, nogil=True)
def _aggregate_rows(cost, centre, r, p1, p2, acc):
    """Left→right and right→left paths, one row per thread."""
    h, w, nd = cost.shape
    for y in numba.prange(h):
        a = np.empty(nd, np.int32)
        b = np.empty(nd, np.int32)
        for direction in range(2):
            xs = 0 if direction == 0 else w - 1
            step = 1 if direction == 0 else -1
            for j in range(nd):
                a[j] = cost[y, xs, j]
                acc[y, xs, j] += a[j]
            x = xs + step
            cprev = centre[y, xs]
            while 0 <= x < w:
                cp = centre[y, x]
                _step(cost[y, x], a, cprev, cp, r, p1, p2, b)
                for j in range(nd):
                    a[j] = b[j]
                    acc[y, x, j] += b[j]
                cprev = cp
                x += step


@numba.njit(cache=True, nogil=True)
def _aggregate_sweep(cost, centre, r, p1, p2, dy, acc):
    """Vertical and diagonal paths (dx = −1, 0, +1) of one vertical direction ``dy``, all rows in
    order; adds into ``acc``. Serial: the two directions run in two threads."""
    h, w, nd = cost.shape
    prev = np.zeros((3, w, nd), np.int32)
    cur = np.zeros((3, w, nd), np.int32)
    y = 0 if dy == 1 else h - 1
    for _ in range(h):
        yq = y - dy
        for x in range(w):
            cp = centre[y, x]
            for k in range(3):  # dx = −1, 0, +1
                xq = x - (k - 1)
                if yq < 0 or yq >= h or xq < 0 or xq >= w:
                    for j in range(nd):
                        cur[k, x, j] = cost[y, x, j]
                else:
                    _step(cost[y, x], prev[k, xq], centre[yq, xq], cp, r, p1, p2, cur[k, x])
                for j in range(nd):
                    acc[y, x, j] += cur[k, x, j]
        prev, cur = cur, prev
        y += dy


def aggregate(cost: np.ndarray, centre: np.ndarray, r: int, p1: int = 7, p2: int = 60) -> np.ndarray:
    """Sum (H, W, 2r + 1) int32 over 8 SGM paths of a band cost volume (:func:`band_costs`).

    The horizontal paths run row-parallel; the downward and the upward sweeps (three paths each)
    run in two threads into their own sums (numba releases the GIL).
    """
    from concurrent.futures import ThreadPoolExecutor

    cost = np.ascontiguousarray(cost)
    h, w, nd = cost.shape
    centre = np.ascontiguousarray(centre, dtype=np.int32)
    acc = np.zeros((h, w, nd), np.int32)
    up = np.zeros((h, w, nd), np.int32)
    with ThreadPoolExecutor(2) as pool:
        down = pool.submit(_aggregate_sweep, cost, centre, int(r), int(p1), int(p2), 1, acc)
        upf = pool.submit(_aggregate_sweep, cost, centre, int(r), int(p1), int(p2), -1, up)
        down.result()
        upf.result()
    _aggregate_rows(cost, centre, int(r), int(p1), int(p2), acc)
    acc += up
    return acc


@numba.njit(cache=True, parallel=True, nogil=True)
def _select(acc, centre, r, uniqueness, disp, best_cost, unique):
    h, w, nd = acc.shape
    for y in numba.prange(h):
        for x in range(w):
            s = acc[y, x]
            jb = 0
            for j in range(1, nd):
                if s[j] < s[jb]:
                    jb = j
            # second best away from the winner's neighbours
            second = 1 << 30
            for j in range(nd):
                if (j < jb - 1 or j > jb + 1) and s[j] < second:
                    second = s[j]
            sub = 0.0
            if 0 < jb < nd - 1:
                den = s[jb - 1] - 2 * s[jb] + s[jb + 1]
                if den > 0:
                    sub = 0.5 * (s[jb - 1] - s[jb + 1]) / den
            disp[y, x] = centre[y, x] - r + jb + sub
            best_cost[y, x] = s[jb]
            unique[y, x] = (second - s[jb]) / max(second, 1)
            # a winner at the band's edge may lie beyond it: not a minimum of the band
            if jb == 0 or jb == nd - 1:
                unique[y, x] = -1.0


@numba.njit(cache=True, nogil=True)
def _right_disparity(acc, centre, r, out_cost, out_disp):
    h, w, nd = acc.shape
    for y in range(h):
        for x in range(w):
            c0 = centre[y, x] - r
            for j in range(nd):
                d = c0 + j
                xr = x - d
                if 0 <= xr < w and acc[y, x, j] < out_cost[y, xr]:
                    out_cost[y, xr] = acc[y, x, j]
                    out_disp[y, xr] = d


def select(acc: np.ndarray, centre: np.ndarray, r: int, uniqueness: float = 0.0):
    """Winner-take-all with parabolic subpixel interpolation.

    Returns (disparity (H, W) float32 px, uniqueness (H, W) float32 — the relative margin of the
    best aggregated cost over the best one not adjacent to it; −1 where the winner sits on the
    band's edge —, right-view integer disparity (H, W) int32, :data:`NO_DISPARITY` where no candidate).
    """
    h, w, nd = acc.shape
    centre = np.ascontiguousarray(centre, dtype=np.int32)
    disp = np.empty((h, w), np.float32)
    best = np.empty((h, w), np.int32)
    uniq = np.empty((h, w), np.float32)
    _select(acc, centre, int(r), float(uniqueness), disp, best, uniq)
    rc = np.full((h, w), np.iinfo(np.int32).max, np.int32)
    rd = np.full((h, w), NO_DISPARITY, np.int32)
    _right_disparity(acc, centre, int(r), rc, rd)
    return disp, uniq, rd
