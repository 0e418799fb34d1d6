"""The supervisor's report: one self-contained HTML file to file with the shoot.

Summary table with badges, the thresholds used, a cross-camera comparison of the responses, then
one section per camera (badges, statistics beside the baselines, detections, exclusions and
outliers, review decision, plots, provenance). Plots are PNGs rendered from the panel's own
widget classes (so the report shows exactly what the panel shows) and embedded as base64, so the
file stands alone. Written atomically (:mod:`studio.session.atomic`).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PySide6.QtGui import QImage

from studio import __version__
from studio.calibration.result import CameraCalibration, Thresholds
from studio.calibration.review import CHECKS, CameraChecks, camera_checks
from studio.gui.calibration.stats_view import detections_text, format_value, label
from studio.gui.calibration.style import BADGE_COLOURS, CHANNELS
from studio.session.atomic import write_text_atomic

PLOT_SIZE = (880, 420)


@dataclass
class CameraSection:
    """What the report says about one camera."""


    camera: str
    description: str
    cal: CameraCalibration | None
    checks: CameraChecks | None
    images: dict[str, bytes] = field(default_factory=dict)   # caption → PNG


def grab_rgb(widget, size=PLOT_SIZE, part=None) -> np.ndarray:
    """Render a widget (shown or not) laid out at ``size`` into an (H, W, 3) uint8 RGB image;
    ``part``: only that child (the plot without its controls, which mean nothing on paper). The
    PNG is encoded later, in the engine (:func:`studio.app.review_steps.png_bytes`): encoding
    on the GUI thread was 15-30 ms of each of the report's 43 steps."""
    widget.resize(*size)
    if widget.layout() is not None:
        widget.layout().activate()   # a hidden widget lays its children out only when asked
    image = (part or widget).grab().toImage().convertToFormat(QImage.Format.Format_RGB888)
    w, h, stride = image.width(), image.height(), image.bytesPerLine()
    return np.frombuffer(image.constBits(), np.uint8, count=stride * h).reshape(h, stride)[:, :w * 3] \
        .reshape(h, w, 3).copy()


def encode_images(comparison: dict[str, np.ndarray], per_camera: dict[str, dict[str, np.ndarray]]):
    """The report's images as PNG bytes (caption → PNG, as :func:`build_report` takes them)."""
    from studio.app.review_steps import png_bytes

    return ({k: png_bytes(v) for k, v in comparison.items()},
            {cam: {k: png_bytes(v) for k, v in imgs.items()} for cam, imgs in per_camera.items()})


def render_images(cals: dict[str, CameraCalibration], thresholds: Thresholds, filters: dict[str, str | None]):
    """Generator drawing the report's plots with the panel's widget classes, off screen.

    Yields ``(fraction, message)`` after each image so the caller can return to the event loop
    between images (the GUI stays responsive); its return value is ``(comparison images,
    camera → images)``, each a caption → (H, W, 3) RGB image dictionary (:func:`encode_images`
    makes them PNGs).
    """
    from studio.gui.calibration.chart_view import ChartView
    from studio.calibration.review import outlier_indices
    from studio.gui.calibration.residual_plot import ResidualPlot
    from studio.gui.calibration.response_plot import ResponsePlot
    from studio.gui.calibration.tone_plot import TonePlot

    total = 4 + 3 + sum(3 + len(set(cal.patches.chart)) for cal in cals.values())
    made = []
    done = 0
    try:
        # the widgets one per step, then every plot in two: its data, then its picture (each
        # half a plot's GUI-thread time: the heartbeat's 50 ms hold on a loaded machine)
        for cls in (ResponsePlot, ChartView, TonePlot, ResidualPlot):
            made.append(cls() if cls is ChartView else cls(deferred=True))
            for _ in getattr(made[-1], "build", ()):
                yield done / total, "report: preparing the plots"
            done += 1
            yield done / total, "report: preparing the plots"
        response, chart, tone, residual = made
        comparison: dict[str, np.ndarray] = {}
        response.set_data(cals, None, filters)
        for c, name in enumerate(CHANNELS):
            response.compare(c, "all cameras", normalise=True)
            yield done / total, f"report: {name} channel of every camera"
            response.flush_legend()
            comparison[f"{name} channel of every camera (normalised)"] = grab_rgb(response, part=response.plot)
            done += 1
            yield done / total, f"report: {name} channel of every camera"
        response.mode.setCurrentText("This camera")
        per_camera: dict[str, dict[str, np.ndarray]] = {}
        for cam, cal in cals.items():
            images = per_camera.setdefault(cam, {})
            response.set_data(cals, cam, filters)
            yield done / total, f"report: {cam} response"
            response.flush_legend()
            images["Spectral response ±1σ"] = grab_rgb(response, part=response.plot)
            done += 1
            yield done / total, f"report: {cam} response"
            outliers = set(outlier_indices(cal, thresholds))
            chart.set_calibration(cal, thresholds, outliers, set())
            for name in dict.fromkeys(cal.patches.chart):
                chart.show_chart(name)
                images[f"{name}: captured vs reconstructed, held-out ΔE₀₀"] = grab_rgb(chart, part=chart.canvas)
                done += 1
                yield done / total, f"report: {cam} {name}"
            tone.set_calibration(cal, thresholds)
            yield done / total, f"report: {cam} tone curve"
            images["Tone curve and its samples"] = grab_rgb(tone)
            done += 1
            yield done / total, f"report: {cam} tone curve"
            residual.set_calibration(cal, thresholds)
            yield done / total, f"report: {cam} residuals"
            images["Residuals"] = grab_rgb(residual)
            done += 1
            yield done / total, f"report: {cam} residuals"
        return comparison, per_camera
    finally:
        for w in made:
            w.deleteLater()


def sections_for(cameras: list[tuple[str, str]], cals: dict[str, CameraCalibration], thresholds: Thresholds,
                 images: dict[str, dict[str, bytes]]) -> list[CameraSection]:
    """One section per rig camera (uncalibrated ones included, so the report shows what is missing)."""
    return [CameraSection(cam, desc.partition("|")[2] or desc, cals.get(cam), camera_checks(cals[cam], thresholds) if cam in cals else None,
                          images.get(cam, {})) for cam, desc in cameras]


def _badge(text: str, badge: str) -> str:
    colour = BADGE_COLOURS.get(badge, BADGE_COLOURS["none"])
    return f"<span class='badge' style='background:{colour}'>{html.escape(text)}</span>"


def _img(caption: str, png: bytes) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f"<figure><img alt='{html.escape(caption)}' src='data:image/png;base64,{data}'>"
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _thresholds_table(t: Thresholds, saved: bool = False) -> str:
    def limit(key: str, value: float) -> str:
        _, unit, scale, _ = CHECKS[key]
        return f"≤ {value * scale:.2f}{' ' + unit if unit else ''}"

    rows = "".join(f"<tr><td>{html.escape(CHECKS[k][0])}</td><td>{limit(k, getattr(t, k)[0])}</td>"
                   f"<td>{limit(k, getattr(t, k)[1])}</td></tr>" for k in CHECKS)
    rows += (f"<tr><td>an outlier is a used patch with held-out relative error &gt; {t.outlier_rel * 100:g} %"
             f" or, on a clear camera, held-out ΔE₀₀ &gt; {t.outlier_de:g}</td><td colspan=2></td></tr>")
    where = ("saved in the session" if saved else "<b>not saved in the session</b>: the studio's defaults "
             "or the reviewer's unsaved edits")
    return (f"<p>These thresholds are {where}. ΔE₀₀ is judged on clear cameras only (a filtered camera is "
            f"not colourimetric; its values are shown in brackets).</p>"
            f"<table><tr><th>check</th><th>pass</th><th>warn</th></tr>{rows}</table><p>Above warn: fail.</p>")


def _summary_table(sections: list[CameraSection]) -> str:
    head = "".join(f"<th>{html.escape(CHECKS[k][0])}</th>" for k in CHECKS)
    rows = []
    for s in sections:
        if s.checks is None:
            rows.append(f"<tr><td><a href='#{s.camera}'>{s.camera}</a></td><td>{html.escape(s.description)}</td>"
                        f"<td>{_badge('not calibrated', 'none')}</td>" + "<td>—</td>" * len(CHECKS) + "<td></td></tr>")
            continue
        cells = "".join(f"<td>{_badge(s.checks.text(k), s.checks.badges.get(k, 'none'))}</td>" for k in CHECKS)
        r = s.cal.review
        review = html.escape(r.status + (f" by {r.reviewer}" if r.reviewer else "") + (f", {r.time}" if r.time else ""))
        rows.append(f"<tr><td><a href='#{s.camera}'>{s.camera}</a></td><td>{html.escape(s.description)}</td>"
                    f"<td>{_badge(s.checks.overall.upper(), s.checks.overall)}</td>{cells}<td>{review}</td></tr>")
    return (f"<table class='summary'><tr><th>camera</th><th>rig</th><th>overall</th>{head}<th>review</th></tr>"
            + "".join(rows) + "</table>")


def _camera_section(s: CameraSection) -> str:
    out = [f"<section id='{s.camera}'><h2>{s.camera} <small>{html.escape(s.description)}</small></h2>"]
    if s.cal is None:
        out.append("<p>No radiometric calibration stored for this camera.</p></section>")
        return "".join(out)
    cal, checks = s.cal, s.checks
    out.append("<p>" + " ".join(_badge(f"{CHECKS[k][0]}: {checks.text(k)}", checks.badges.get(k, "none"))
                                for k in CHECKS) + "</p>")
    r = cal.review
    out.append(f"<p><b>Review</b>: {html.escape(r.status)}{' by ' + html.escape(r.reviewer) if r.reviewer else ''}"
               f"{', ' + html.escape(r.time) if r.time else ''}{' — ' + html.escape(r.note) if r.note else ''}</p>")
    methods = list(cal.baselines)
    keys = list(dict.fromkeys([*cal.stats, *[k for b in cal.baselines.values() for k in b]]))
    head = "".join(f"<th>{html.escape(m)}</th>" for m in [cal.method, *methods])
    body = "".join("<tr><td>" + html.escape(label(k)) + "</td>" + "".join(
        f"<td>{format_value(k, src[k]) if k in src else '—'}</td>" for src in [cal.stats, *cal.baselines.values()])
        + "</tr>" for k in keys)
    out.append(f"<table><tr><th>statistic</th>{head}</tr>{body}</table>")
    outliers = [cal.patches.key(i) for i in checks.outliers]
    out.append(f"<p><b>Method</b>: {html.escape(cal.method)}, α = {cal.alpha:g}. <b>Detections</b>: "
               f"{html.escape(detections_text(cal))}.<br><b>Excluded by the supervisor</b>: "
               f"{html.escape(', '.join(cal.excluded) or 'none')}.<br><b>Outliers</b>: "
               f"{html.escape(', '.join(outliers) or 'none')}.</p>")
    out.extend(_img(caption, png) for caption, png in s.images.items())
    out.append("<details><summary>Provenance</summary><pre>"
               + html.escape(json.dumps(cal.provenance, indent=1, ensure_ascii=False)) + "</pre></details></section>")
    return "".join(out)


CSS = """body{font-family:system-ui,sans-serif;margin:2em;color:#222;max-width:1100px}
table{border-collapse:collapse;margin:.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#f0f0f0}.badge{color:#fff;border-radius:3px;padding:1px 6px;white-space:nowrap;margin-right:3px}
figure{display:inline-block;margin:.5em}img{max-width:880px;border:1px solid #ccc}
figcaption{font-size:90%;color:#555}section{border-top:2px solid #ddd;margin-top:2em}small{color:#777}"""


def build_report(session_name: str, session_path: str, sections: list[CameraSection], thresholds: Thresholds,
                 comparison: dict[str, bytes], source: dict | None = None, thresholds_saved: bool = False) -> str:
    """The report's HTML."""
    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    calibrated = [s for s in sections if s.cal is not None]
    parts = [(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Radiometric calibration review — "
              f"{html.escape(session_name)}</title><style>{CSS}</style></head><body>"),
             f"<h1>Radiometric calibration review — {html.escape(session_name)}</h1>",
             f"<p>Session <code>{html.escape(session_path)}</code>; {len(calibrated)} of {len(sections)} cameras "
             f"calibrated. Report generated {now} by six-primary studio {html.escape(__version__)}"
             + (f"; session source: <code>{html.escape(json.dumps(source))}</code>" if source else "") + ".</p>",
             "<h2>Summary</h2>", _summary_table(sections), "<h2>Thresholds used</h2>", _thresholds_table(thresholds, thresholds_saved)]
    if comparison:
        parts.append("<h2>Responses compared across cameras</h2>")
        parts.extend(_img(c, png) for c, png in comparison.items())
    parts.extend(_camera_section(s) for s in sections)
    parts.append("</body></html>")
    return "\n".join(parts)


def export_report(path: str | Path, session_name: str, session_path: str, cameras: list[tuple[str, str]],
                  cals: dict[str, CameraCalibration], thresholds: Thresholds, filters: dict[str, str | None],
                  source: dict | None = None, thresholds_saved: bool = False) -> Path:
    """Render and write the report in one go (scripts; the panel drives :func:`render_images`
    step by step instead and writes in the engine). Returns the written path."""
    gen = render_images(cals, thresholds, filters)
    while True:
        try:
            next(gen)
        except StopIteration as stop:
            comparison, images = encode_images(*stop.value)
            break
    text = build_report(session_name, session_path, sections_for(cameras, cals, thresholds, images), thresholds,
                        comparison, source, thresholds_saved)
    return write_text_atomic(path, text)
