"""The kernel warm-up (run by scripts/bootstrap and at GUI start) calls every kernel."""

from studio.core.warmup import warm_up


def test_warm_up_reports_progress_to_the_end():
    seen = []
    seconds = warm_up(lambda f, m: seen.append((f, m)))
    assert seconds > 0
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert any("temporal" in m for _, m in seen) and any("skin fit" in m for _, m in seen)
