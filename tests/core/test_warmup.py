"""The kernel warm-up (run by scripts/bootstrap and at GUI start) calls every kernel."""

from studio.core.warmup import warm_up


def test_warm_up_reports_progress_to_the_end():
    """The whole studio's warm-up (the GUI's and bootstrap's) covers the core and the stereo."""
    from studio.app.warmup import warm_up as warm_up_all

    seen = []
    seconds = warm_up_all(lambda f, m: seen.append((f, m)))
    assert seconds > 0
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any("temporal" in m for _, m in seen) and any("skin fit" in m for _, m in seen)
    assert any("stereo" in m for _, m in seen)


def test_large_textures_use_the_warmed_up_kernels_without_compiling():
    """Blocks of a large texture must have the array types of the warm-up's small calls: a new
    type means a fresh compile (tens of seconds) in the middle of a user's first big run."""
    import numpy as np

    from studio.core import inversion_kernel as IK
    from studio.core.chromophores import invert
    from studio.core.primaries import SixPrimaryModel

    warm_up()
    before = {k: len(f.signatures) for k, f in (("six", IK.invert_texels), ("temporal", IK.invert_temporal))}
    model = SixPrimaryModel.from_library(lut_size=(8, 8))
    px = np.repeat(model.render(np.array([0.04]), np.array([0.006])).astype(np.float32), 300_000, axis=0)
    ref = invert(px, model, "six")
    invert(px, model, "temporal", reference=ref)
    after = {k: len(f.signatures) for k, f in (("six", IK.invert_texels), ("temporal", IK.invert_temporal))}
    assert after == before
