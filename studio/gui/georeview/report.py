"""The geometry & sync report: one self-contained HTML file, the radiometric report's format.

Summary tables (cameras, pairs, sync per recording and camera) with the badges and decisions,
the thresholds used, then per camera its figures and plots (residual vectors on a board frame,
histogram + QQ, per-view RMS, coverage / uncertainty / cross-validation maps, parameters ±σ,
views used, rejected and excluded, provenance), per pair its pose, vertical disparity and
triangulation, per recording the sync timeline. The plots are the panel's own widgets rendered
off screen (:func:`studio.gui.calibration.report.grab_rgb`) a part per turn of the event loop;
PNG encoding and the atomic write run in the engine
(:func:`studio.app.review_steps.png_bytes`, :func:`studio.app.review_steps.write_report`).
"""

from __future__ import annotations

import datetime as _dt
import html
import json
from pathlib import Path

import numpy as np

from studio import __version__
from studio.app.geo_review import SYNC_SUBJECT
from studio.calibration.geometric.review import GEO_CHECKS
from studio.gui.calibration.report import CSS, _badge, _img, grab_rgb

PLOT = (900, 430)


def _limits(t) -> str:
    rows = []
    for k, (title, unit, scale, subject) in GEO_CHECKS.items():
        a, b = getattr(t, k)
        rows.append(f"<tr><td>{html.escape(title)}</td><td>{subject}</td><td>≤ {a * scale:g}{unit}</td>"
                    f"<td>≤ {b * scale:g}{unit}</td></tr>")
    return "<table><tr><th>check</th><th>judges</th><th>pass</th><th>warn</th></tr>" + "".join(rows) + "</table>"


def _decision(model, s: str) -> str:
    d = model.decision(s)
    return html.escape(d.status + (f" by {d.reviewer}" if d.reviewer else "") + (f", {d.time}" if d.time else "")
                       + (f" — {d.note}" if d.note else ""))


def _verdict_row(model, s: str, verdict, keys) -> str:
    cells = "".join(f"<td>{_badge(verdict.text(k), verdict.badges.get(k, 'none'))}</td>" for k in keys)
    return (f"<tr><td><a href='#{s}'>{s}</a></td><td>{_badge(verdict.overall.upper(), verdict.overall)}</td>{cells}"
            f"<td>{_decision(model, s)}</td></tr>")


def build_html(model, images: dict[str, dict[str, bytes]], saved: bool) -> str:
    """The report's HTML from the model's state and the plots' PNGs (section → caption → PNG)."""
    r = model.review
    now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    cam_keys = [k for k, v in GEO_CHECKS.items() if v[3] == "camera"]
    pair_keys = [k for k, v in GEO_CHECKS.items() if v[3] == "pair"]
    sync_keys = [k for k, v in GEO_CHECKS.items() if v[3] == "sync"]
    head = lambda keys: "".join(f"<th>{html.escape(GEO_CHECKS[k][0])}</th>" for k in keys)  # noqa: E731
    name = r.session.manifest.name
    out = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Geometry and sync review — {html.escape(name)}"
           f"</title><style>{CSS}</style></head><body><h1>Geometry and sync review — {html.escape(name)}</h1>",
           f"<p>Session <code>{html.escape(str(r.root))}</code>; {len(r.geometries)} of "
           f"{len(r.session.manifest.rig.cameras)} cameras calibrated. Report generated {now} by six-primary studio "
           f"{html.escape(__version__)}.</p>"]
    if r.errors or r.notes:
        out.append("<p><b>Notes</b>: " + "<br>".join(html.escape(f"{c}: {e}") for c, e in r.errors.items())
                   + "<br>".join(html.escape(n) for n in r.notes) + "</p>")
    out.append(f"<h2>Cameras</h2><table><tr><th>camera</th><th>overall</th>{head(cam_keys)}<th>review</th></tr>"
               + "".join(_verdict_row(model, c, model.cameras[c], cam_keys) for c in model.cameras) + "</table>")
    out.append(f"<h2>Stereo pairs</h2><table><tr><th>pair</th><th>overall</th>{head(pair_keys)}<th>review</th></tr>"
               + "".join(_verdict_row(model, p, model.pairs[p], pair_keys) for p in model.pairs) + "</table>")
    rows = "".join(f"<tr><td>{html.escape(s)}</td><td>{_badge(v.overall.upper(), v.overall)}</td>"
                   + "".join(f"<td>{_badge(v.text(k), v.badges.get(k, 'none'))}</td>" for k in sync_keys) + "</tr>"
                   for s, v in model.sync.items())
    out.append(f"<h2 id='sync'>Strobe sync</h2><p>Review: {_decision(model, SYNC_SUBJECT)}</p><table><tr>"
               f"<th>recording/camera</th><th>overall</th>{head(sync_keys)}</tr>{rows}</table>")
    for rec, cams in r.sync.items():
        trs = "".join(f"<tr><td>{c}</td><td>{t.status}</td><td>{t.offset_ms:.3f}</td><td>{t.drift_ppm:+.1f}</td>"
                      f"<td>{t.readout_ms:.2f}</td><td>{t.edge_rms_us:.1f}</td>"
                      f"<td>{t.flashes_logged - len(t.missed)} / {t.flashes_logged}</td>"
                      f"<td>{html.escape('; '.join(t.warnings) or '—')}</td></tr>" for c, t in cams.items())
        out.append(f"<h3>{html.escape(rec)}</h3><table><tr><th>camera</th><th>status</th><th>frame 0 after REC (ms)</th>"
                   f"<th>drift (ppm)</th><th>readout (ms)</th><th>edge RMS (µs)</th><th>flashes found</th>"
                   f"<th>warnings</th></tr>{trs}</table>")
        out.extend(_img(c, png) for c, png in images.get(f"sync:{rec}", {}).items())
    out.append("<h2>Thresholds used</h2><p>These thresholds are "
               + ("saved in the session" if saved else "<b>not saved in the session</b> (defaults or unsaved edits)")
               + ".</p>" + _limits(model.thresholds) + "<p>Above warn: fail.</p>")
    for cam, d in r.diagnostics.items():
        g, v = r.geometries[cam], model.cameras[cam]
        out.append(f"<section id='{cam}'><h2>{cam}</h2><p>"
                   + " ".join(_badge(f"{GEO_CHECKS[k][0]}: {v.text(k)}", v.badges.get(k, 'none')) for k in v.values)
                   + f"</p><p><b>Review</b>: {_decision(model, cam)}</p>"
                   f"<p>{len(d.views)} views, {len(d.points)} corners; RMS {d.rms:.3f} px; bias x {d.bias[0]:+.3f}, "
                   f"y {d.bias[1]:+.3f} px; σ x {d.sigma[0]:.3f}, y {d.sigma[1]:.3f} px; outlier limit "
                   f"{d.outlier_limit_px:.3f} px; coverage {d.coverage_share:.0%} of {d.coverage.size} cells; "
                   f"cross-validation RMS difference {d.cv_rms:.3f} px (halves of {len(d.halves[0])} and "
                   f"{len(d.halves[1])} views).</p>")
        out.append("<table><tr><th>parameter</th><th>value</th><th>±1σ</th></tr>" + "".join(
            f"<tr><td>{html.escape(k)}</td><td>{val:.6g}</td><td>{s:.3g}</td></tr>" for k, (val, s) in d.params.items())
            + "</table>")
        rej = g.views_rejected
        out.append("<p><b>Rejected or excluded views</b>: " + (html.escape("; ".join(f"{k}: {x}" for k, x in rej.items()))
                                                               or "none") + "</p>")
        out.extend(_img(c, png) for c, png in images.get(cam, {}).items())
        out.append("<details><summary>Provenance</summary><pre>"
                   + html.escape(json.dumps(g.provenance, indent=1, ensure_ascii=False, default=str))
                   + "</pre></details></section>")
    for name_, p in r.pairs.items():
        st = p.dy_stats()
        out.append(f"<section id='{name_}'><h2>pair {name_}</h2><p><b>Review</b>: {_decision(model, name_)}</p>"
                   f"<p>baseline {p.baseline_mm:.3f} mm; relative rotation {p.rotation_deg:.3f}°; t "
                   f"{np.array2string(p.relative_t_mm, precision=2)} mm; vertical disparity RMS {st['rms']:.3f}, "
                   f"median {st['median']:.3f}, p95 {st['p95']:.3f}, max {st['max']:.3f} px over {p.dy.size} corners; "
                   f"triangulated board RMS {p.triangulation_rms_mm:.3f} mm over {p.views} views.</p>")
        out.extend(_img(c, png) for c, png in images.get(name_, {}).items())
        out.append("</section>")
    out.append("</body></html>")
    return "\n".join(out)


def report_parts(panel, path: Path) -> list:
    """The report as a list of GUI steps (each shows one subject or grabs one plot), ending in the
    engine job that encodes the PNGs and writes the file."""
    from studio.app.review_steps import png_bytes, write_report

    r, model = panel.model.review, panel.model
    grabs: dict[str, dict[str, np.ndarray]] = {}
    cv, pv, sv = panel.camera_view, panel.pair_view, panel.sync_view
    parts = []

    def grab(section, caption, widget):
        return lambda: grabs.setdefault(section, {}).__setitem__(caption, grab_rgb(widget, PLOT))

    for cam in r.diagnostics:
        parts += cv.parts(cam, r.diagnostics[cam], r.residual_plots[cam], r.frames.get(cam), model.cameras[cam],
                          model.wanted.get(cam, set()), GEO_CHECKS)
        parts += [grab(cam, "Residual vectors on a board frame", cv.field), grab(cam, "Residual histogram and QQ", cv.histqq),
                  grab(cam, "Per-view RMS (red: outlier, grey: excluded)", cv.views.plot),
                  grab(cam, "Coverage of detected corners", cv.coverage),
                  grab(cam, "Projection uncertainty", cv.uncertainty),
                  grab(cam, "Cross-validation difference / 1σ", cv.cross)]
    for name in r.pairs:
        parts.append(lambda n=name: pv.show_pair(r.pairs[n], model.pairs[n], GEO_CHECKS))
        parts += [grab(name, "Rectified vertical disparity", pv.hist), grab(name, "Vertical disparity map", pv.map)]
    for rec in r.sync:
        parts.append(lambda x=rec: sv.recording.setCurrentText(x))
        parts.append(grab(f"sync:{rec}", "Flash timeline and edge residuals", sv.plots))

    def write():
        saved = model.thresholds_saved

        def make() -> str:
            pngs = {s: {c: png_bytes(a) for c, a in caps.items()} for s, caps in grabs.items()}
            return build_html(model, pngs, saved)

        panel._job(write_report, path, make, name=f"write {path.name}",
                   on_done=lambda p: (panel.report_button.setEnabled(True), panel.report_written.emit(str(p)),
                                      panel.message.setText(f"report written: {p}")),
                   on_fail=lambda: panel.report_button.setEnabled(True))

    parts.append(lambda: panel.subject and panel._show_subject(panel.subject))
    parts.append(write)
    return parts
