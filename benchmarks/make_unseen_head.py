"""Write a head mesh the studio has never seen, for ``studio synth --mesh`` (benchmarks/bench_stereo.py).

Not the studio's procedural head (:mod:`studio.synth.face_mesh`) reworded: a different base
shape, different features, a different triangulation. All of it is generated here, from nothing
but numpy (public domain by construction):

* base: an ellipsoid (semi-axes 80 × 118 × 102 mm, centred 10 mm below the eye line), broader and
  rounder than the studio's egg-shaped superellipsoid;
* features as displacements along the ellipsoid's normal, built from distance fields instead of
  the studio's Gaussian bumps: a nose as a rounded wedge (distance to a segment from the nasion
  to the tip, widening downward), a brow ridge as a raised band, eye sockets as smoothstep dents
  with a 12 mm eyeball cap, lips as two ridges, a square chin, cheekbones — and twelve seeded
  random bumps (1–3 mm, 15–35 mm wide) that make it asymmetric like a real face;
* UVs in the face layout's chart (u across the face: 1 UV = 225 mm of arc at 85 mm radius; v up,
  ``y = 225·v − 140``), so the studio's skin maps and expressions apply;
* a 181 × 181 grid split along alternating diagonals (64,800 triangles).

Run: ``python benchmarks/make_unseen_head.py OUT.ply [--seed N]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from studio.synth.mesh_io import write_ply

UV_SPAN = 225.0
Y0 = -140.0
ARC_RADIUS = 85.0
AXES = np.array([80.0, 118.0, 102.0])
CENTRE_Y = -10.0


def smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def base(theta, phi):
    a, b, c = AXES
    return np.stack([a * np.cos(phi) * np.sin(theta), CENTRE_Y + b * np.sin(phi), c * np.cos(phi) * np.cos(theta)], -1)


def features(x, y, rng):
    ax = np.abs(x)
    d = np.zeros_like(x)
    # nose: distance to the segment nasion (0, 0) → tip (0, −46), a wedge widening downward
    t = np.clip(-y / 46.0, 0.0, 1.0)
    dist = np.hypot(x, np.where((y <= 0) & (y >= -46), 0.0, np.minimum(np.abs(y), np.abs(y + 46))))
    width = 5.0 + 9.0 * t
    d += (4.0 + 16.0 * t ** 1.2) * smoothstep(1.0 - dist / width)
    d += 3.5 * smoothstep(1.0 - np.hypot(ax - 13.0, y + 44.0) / 8.0)          # alae
    # brow ridge: a band above the eyes
    d += 4.0 * smoothstep(1.0 - np.abs(y - 16.0) / 8.0) * smoothstep(1.0 - ax / 55.0)
    # eye sockets with the eyeball cap
    r = np.hypot(ax - 31.0, (y - 1.0) * 1.2)
    d -= 9.0 * smoothstep(1.0 - r / 22.0)
    d += 8.0 * np.sqrt(np.clip(1.0 - (np.hypot(ax - 32.0, y * 1.15) / 12.5) ** 2, 0.0, 1.0))
    # cheekbones, lips, chin
    d += 5.0 * smoothstep(1.0 - np.hypot((ax - 45.0) / 1.3, y + 22.0) / 20.0)
    d += 4.0 * smoothstep(1.0 - np.hypot(x / 24.0, (y + 68.0) / 5.0))
    d += 3.5 * smoothstep(1.0 - np.hypot(x / 22.0, (y + 79.0) / 6.0))
    d += 6.0 * smoothstep(1.0 - np.maximum(np.abs(x) / 22.0, np.abs(y + 104.0) / 12.0))
    # random asymmetric bumps
    for _ in range(12):
        cx, cy = rng.uniform(-60, 60), rng.uniform(-110, 60)
        s, hgt = rng.uniform(15, 35), rng.uniform(1.0, 3.0) * rng.choice([-1, 1])
        d += hgt * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s * s))
    return d


def make(n: int = 181, seed: int = 7):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    u, v = np.meshgrid(t, t[::-1])
    x = (u - 0.5) * UV_SPAN
    y = v * UV_SPAN + Y0
    theta = x / ARC_RADIUS
    phi = np.arcsin(np.clip((y - CENTRE_Y) / AXES[1], -0.98, 0.98))
    p = base(theta, phi)
    eps = 1e-3
    nrm = np.cross(base(theta + eps, phi) - base(theta - eps, phi), base(theta, phi + eps) - base(theta, phi - eps))
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    p = p + features(x, y, rng)[..., None] * nrm
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    alt = ((np.arange(n - 1)[:, None] + np.arange(n - 1)[None, :]) % 2).astype(bool)
    f1 = np.where(alt[..., None], np.stack([a, c, d], -1), np.stack([a, c, b], -1))
    f2 = np.where(alt[..., None], np.stack([a, d, b], -1), np.stack([b, c, d], -1))
    faces = np.concatenate([f1.reshape(-1, 3), f2.reshape(-1, 3)])
    return p.reshape(-1, 3).astype(np.float32), faces.astype(np.int32), np.stack([u.ravel(), v.ravel()], -1).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args()
    v, f, uv = make(seed=a.seed)
    write_ply(Path(a.out), v, f, uv)
    print(f"{a.out}: {len(v)} vertices, {len(f)} triangles")


if __name__ == "__main__":
    main()
