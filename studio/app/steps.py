"""The processing steps of a session and the state of each, derived from the manifest.

A step registers a :class:`StepSpec`: its name, what it runs per (``camera``, ``pair``, ``take`` or
``session``), the artifact kind it records in the manifest, and optionally how to read a subject
and a state from such an artifact. :func:`session_status` gives, for every registered step and
every subject of the session, a :class:`StepStatus` — ``done``, ``missing``, ``failed`` (with its
error) or ``attention`` (done, but a reviewer rejected it, say) — computed from the artifacts list
alone, so it is true after a crash, in another process and on a farm (nothing is remembered as
"running"). Failures of a run in this process are added with :meth:`StepBoard.failed`.

To add a step (sync, geometric calibration, reconstruction, …)::

    from studio.app.steps import StepSpec, register
    register(StepSpec("sync", "Strobe synchronisation", per="take", artifact_kind="sync-offsets",
                      command="studio sync SESSION"))

and record its outputs with ``Session.add_artifact(Artifact(name, kind, path, step=..., params=
{"take": ...}))``; the session browser then shows its state per take.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from studio.reconstruct.artifacts import SUMMARY_KIND

__all__ = ["StepSpec", "StepStatus", "StepBoard", "STEPS", "register", "subjects", "session_status"]

PER = ("camera", "pair", "take", "session")


@dataclass(frozen=True)
class StepSpec:
    name: str
    title: str
    per: str                                      # camera | pair | take | session
    artifact_kind: str = ""                        # manifest artifacts of this kind are its outputs
    command: str = ""                             # how to run it (shown when it is missing)
    subject: Callable | None = None               # artifact → subject id (default: params[per] or name suffix)
    state: Callable | None = None                 # (artifact) → (state, detail); default ("done", "")
    derive: Callable | None = None                # (manifest, subject) → (state, detail) for steps with no artifact

    def __post_init__(self) -> None:
        if self.per not in PER:
            raise ValueError(f"step {self.name}: per must be one of {PER}, got {self.per!r}")


@dataclass
class StepStatus:
    step: str
    title: str
    subject: str
    state: str            # done | missing | failed | attention
    detail: str = ""
    error: str = ""


STEPS: list[StepSpec] = []


def register(spec: StepSpec) -> StepSpec:
    """Add a step to the registry (a step of that name is replaced)."""
    STEPS[:] = [s for s in STEPS if s.name != spec.name] + [spec]
    return spec


def subjects(manifest, per: str) -> list[str]:
    """The session's subjects for a step run per ``per``, in manifest order."""
    if per == "camera":
        return [c.id for c in manifest.rig.cameras]
    if per == "pair":
        return [f"pair{k}" for k in manifest.rig.pairs()]
    if per == "take":
        return [t.name for t in manifest.takes]
    return ["session"]


def _default_subject(spec: StepSpec, artifact) -> str:
    value = artifact.params.get(spec.per) if isinstance(artifact.params, dict) else None
    if value is not None:
        return f"pair{value}" if spec.per == "pair" and not str(value).startswith("pair") else str(value)
    return artifact.name.rsplit("-", 1)[-1] if spec.per != "session" else "session"


def session_status(manifest, steps: list[StepSpec] | None = None) -> list[StepStatus]:
    """Every registered step × subject of the session with its state (see the module docstring)."""
    out = []
    for spec in steps if steps is not None else STEPS:
        found = {}
        if spec.artifact_kind:
            for a in manifest.artifacts:
                if a.kind == spec.artifact_kind:
                    found[(spec.subject or (lambda art, s=spec: _default_subject(s, art)))(a)] = a
        for subject in subjects(manifest, spec.per):
            if spec.derive is not None:
                state, detail = spec.derive(manifest, subject)
            elif subject in found:
                state, detail = spec.state(found[subject]) if spec.state else ("done", "")
            else:
                state, detail = "missing", (f"run: {spec.command}" if spec.command else "")
            out.append(StepStatus(spec.name, spec.title, subject, state, detail))
    return out


@dataclass
class StepBoard:
    """The states of a session's steps, with the failures of runs in this process on top."""

    failures: dict[tuple[str, str], str] = field(default_factory=dict)

    def failed(self, step: str, subject: str, error: str) -> None:
        self.failures[(step, subject)] = error

    def succeeded(self, step: str, subject: str) -> None:
        self.failures.pop((step, subject), None)

    def status(self, manifest) -> list[StepStatus]:
        rows = session_status(manifest)
        for r in rows:
            err = self.failures.get((r.step, r.subject))
            if err and r.state != "done":
                r.state, r.error = "failed", err
        return rows


# -- the steps that exist today ---------------------------------------------------------------------
def _footage(manifest, take: str):
    t = manifest.take(take)
    have, cams = len(t.videos), len(manifest.rig.cameras)
    if have == cams:
        return "done", f"{cams} videos, {sum(v.frames for v in t.videos.values()) // max(have, 1)} frames each"
    return "missing", (f"{have} of {cams} cameras' videos" if have else "footage not imported from the cameras yet")


def _review(artifact):
    status = artifact.params.get("review", "pending")
    if status == "accepted":
        return "done", "accepted"
    if status == "rejected":
        return "attention", "rejected by the reviewer: re-calibrate or re-solve"
    return "missing", "waiting for the supervisor's review"


register(StepSpec("footage", "Footage", "take", derive=_footage))
register(StepSpec("calibrate radiometric", "Radiometric calibration", "camera", "radiometric-calibration",
                  command="studio calibrate radiometric SESSION",
                  state=lambda a: ("done", f"{a.params.get('method', '')}, α = {a.params.get('alpha', 0):.3g}")))
register(StepSpec("calibrate geometric", "Geometric calibration", "camera", "geometric-calibration",
                  command="studio sync SESSION; studio calibrate geometric SESSION",
                  state=lambda a: ("done", f"{a.params.get('model', '')}, {a.params.get('rms_px') or 0:.3f} px")))
register(StepSpec("review radiometric", "Calibration review", "camera", "radiometric-calibration",
                  command="the calibration review panel, or studio calibrate review", state=_review))



def _reconstruction(artifact):
    p = artifact.params
    detail = f"{p.get('flashes', 0)} flashes, {p.get('triangles', 0):,} triangles"
    if p.get("problems"):
        return "attention", detail + f"; {p['problems']} problem(s): see studio reconstruct's summary"
    return "done", detail


register(StepSpec("reconstruct", "Reconstruction (meshes per flash)", "take", SUMMARY_KIND,
                  command="studio reconstruct SESSION --take TAKE", state=_reconstruction))
