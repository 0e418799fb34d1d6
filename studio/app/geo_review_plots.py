"""The geometry & sync review's plot arrays, made in the engine (Qt-free).

Per camera the residual histogram and QQ plot of the normalised residuals (both axes pooled,
each divided by its own σ: the bins :data:`studio.app.review_plots.Z_EDGES` and quantiles of the
radiometric review), per view its RMS; per camera and recording the strobe timeline (the rig
log's flashes against what the camera recorded), the clock's offset, drift and readout. The
widgets only ``setData`` these.

Units: residuals px (``z`` in σ), times rig seconds (``*_ms`` milliseconds, ``*_us`` µs), drift
parts per million of the nominal frame period.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from studio.app.review_plots import Z_EDGES, normal_quantiles

__all__ = ["ResidualPlot", "residual_plot", "SyncTimeline", "sync_timelines", "display_image"]

#: pulse status → the timeline's row mark (status names of studio.sync.checks)
FOUND = ("seen",)


@dataclass(frozen=True)
class ResidualPlot:
    """``z_counts`` (32,) over :data:`Z_EDGES`, ``gauss_y`` the N(0, 1) it should follow at
    ``gauss_x``; the QQ plot ``quantiles`` (n,) against ``z_sorted`` (n,)."""

    z_counts: np.ndarray
    gauss_x: np.ndarray
    gauss_y: np.ndarray
    quantiles: np.ndarray
    z_sorted: np.ndarray


def residual_plot(residuals: np.ndarray) -> ResidualPlot:
    """Histogram and QQ data of (N, 2) residuals (px), each axis normalised by its σ."""
    r = np.asarray(residuals, float).reshape(-1, 2)
    sigma = r.std(axis=0)
    z = (r / np.where(sigma > 0, sigma, 1.0)).ravel()
    counts = np.histogram(np.clip(z, -4, 4), Z_EDGES)[0]
    x = np.linspace(-4.0, 4.0, 200)
    width = Z_EDGES[1] - Z_EDGES[0]
    y = z.size * width * np.exp(-x ** 2 / 2) / np.sqrt(2 * np.pi)
    return ResidualPlot(counts, x, y, normal_quantiles(z.size), np.sort(z))


@dataclass
class SyncTimeline:
    """One camera in one recording: every pulse of the rig log (``time_s`` (P,), ``label`` (P,):
    flash ≥ 0, mark < 0, ``status`` (P,) as the camera recorded it, ``found`` (P,) bool); the
    matched edges (``edge_time_s`` (E,), ``edge_residual_us`` (E,)); the clock: ``offset_ms``
    frame 0 after REC START, ``period_s``, ``drift_ppm`` against the rig's nominal frame period,
    ``readout_ms``; ``missed`` flashes of the log not found; ``warnings``."""

    recording: str
    camera: str
    status: str
    time_s: np.ndarray
    label: np.ndarray
    pulse_status: list[str]
    found: np.ndarray
    edge_time_s: np.ndarray
    edge_residual_us: np.ndarray
    offset_ms: float
    period_s: float
    drift_ppm: float
    readout_ms: float
    flashes_logged: int
    missed: list[int]
    split_rows: dict[int, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def synced(self) -> bool:
        return self.status == "synced"

    @property
    def edge_rms_us(self) -> float:
        r = self.edge_residual_us[np.isfinite(self.edge_residual_us)]
        return float(np.sqrt(np.mean(r ** 2))) if r.size else float("nan")

    @property
    def missed_share(self) -> float:
        return len(self.missed) / self.flashes_logged if self.flashes_logged else float("nan")


def sync_timelines(rs, frame_rate: float) -> dict[str, SyncTimeline]:
    """camera → :class:`SyncTimeline` of a :class:`studio.sync.result.RecordingSync`."""
    ev = rs.events
    nominal = 1.0 / frame_rate if frame_rate else float("nan")
    out = {}
    for cam, cs in rs.cameras.items():
        pulses = sorted(cs.pulses, key=lambda p: p["time_s"])
        t = np.array([p["time_s"] for p in pulses], float)
        lab = np.array([p["label"] for p in pulses], int)
        status = [str(p["status"]) for p in pulses]
        used = [e for e in cs.edges if e.get("used") and e.get("residual_us") is not None]
        et = []
        for e in used:
            lab_e = e.get("label")
            match = [p["time_s"] for p in pulses if p["label"] == lab_e]
            et.append(match[0] if match else np.nan)
        missed = [int(p["label"]) for p in pulses if p["label"] >= 0 and p["status"] not in FOUND]
        if not pulses:   # a camera that found nothing: every flash of the log is missed
            missed = list(range(int(ev.flashes_s.size)))
        trigger = ev.trigger_s if ev.trigger_s is not None else 0.0
        synced = cs.synced
        out[cam] = SyncTimeline(
            rs.recording, cam, cs.status, t, lab, status, np.array([s in FOUND for s in status], bool),
            np.array(et, float), np.array([e["residual_us"] for e in used], float),
            (cs.start_s - trigger) * 1e3 if synced else float("nan"),
            float(cs.frame_period_s) if synced else float("nan"),
            (cs.frame_period_s / nominal - 1) * 1e6 if synced and np.isfinite(nominal) else float("nan"),
            cs.readout_s * 1e3 if synced and cs.readout_s is not None else float("nan"),
            int(ev.flashes_s.size), missed,
            {int(p["label"]): float(p["split_row"]) for p in pulses if p["label"] >= 0 and p.get("split_row") is not None},
            list(cs.warnings))
    return out


def display_image(linear: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 sRGB-encoded picture of a camera-linear image, auto-exposed (for the eye
    only: studio.reconstruct.display's encoding)."""
    from studio.reconstruct.display import display_rgb8, exposure_scale

    lin = np.asarray(linear, np.float32)
    flat = lin.reshape(-1, lin.shape[-1])
    return display_rgb8(flat, exposure_scale(flat[:: max(1, flat.shape[0] // 20000)])).reshape(lin.shape)
