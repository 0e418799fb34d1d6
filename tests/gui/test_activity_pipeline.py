"""The activity panel's Pipeline tab (issue 14 §1): the open session's steps with their states,
run and re-run from the GUI, on a graph of the test's own (tests/pipeline_graph.py) so the rules
are the real pipeline's and the steps take milliseconds."""

from __future__ import annotations

import pytest
from gui_support import open_session

pytestmark = pytest.mark.gui


@pytest.fixture
def graph(tmp_path, monkeypatch):
    from pipeline_graph import make_graph

    return make_graph(tmp_path, monkeypatch)


def _states(view) -> dict[str, dict[str, str]]:
    """{step: {subject: state}} as the tree shows them."""
    out = {}
    for i in range(view.tree.topLevelItemCount()):
        item = view.tree.topLevelItem(i)
        out[item.data(0, 0x0100)] = {item.child(k).text(0): item.child(k).text(2) for k in range(item.childCount())}
    return out


def test_the_pipeline_tab_shows_the_graph_and_runs_and_reruns_a_step(main_window, qtbot, graph):
    root, calls, _params = graph
    view = main_window.panels["activity"].pipeline
    with qtbot.waitSignal(view.updated, timeout=20000):
        assert open_session(main_window, qtbot, root)
    assert [v.name for v in view.steps] == ["upper", "join"]
    assert _states(view) == {"upper": {"a": "missing", "b": "missing"}, "join": {"session": "missing"}}
    assert "3 subject(s) to run" in view.title.text()
    assert "after upper" in view.tree.topLevelItem(1).text(3)

    view.select_step("upper")                                    # run one step: only it runs
    with qtbot.waitSignal(view.updated, timeout=20000):
        view.run_button.click()
    assert calls == [("upper", ["a", "b"])]
    assert _states(view)["upper"] == {"a": "done", "b": "done"} and _states(view)["join"] == {"session": "missing"}
    assert "upper: 2 done (a, b)" in view.log.toPlainText()
    assert view.selected_step() == "upper"                       # the selection survives the refresh

    with qtbot.waitSignal(view.updated, timeout=20000):          # run again: nothing to do
        view.run_button.click()
    assert calls == [("upper", ["a", "b"])] and "2 already done" in view.log.toPlainText()
    with qtbot.waitSignal(view.updated, timeout=20000):          # re-run: every subject again
        view.rerun_button.click()
    assert calls[-1] == ("upper", ["a", "b"]) and len(calls) == 2


def test_a_failed_subject_shows_its_error_and_a_changed_input_shows_stale(main_window, qtbot, graph):
    root, calls, _params = graph
    view = main_window.panels["activity"].pipeline
    with qtbot.waitSignal(view.updated, timeout=20000):
        assert open_session(main_window, qtbot, root)
    view.select_step("upper")
    with qtbot.waitSignal(view.updated, timeout=20000):
        view.run_button.click()
    (root / "in" / "b.txt").write_text("fail")                  # an input changed outside the studio
    with qtbot.waitSignal(view.updated, timeout=20000):
        view.refresh_button.click()
    assert _states(view)["upper"] == {"a": "done", "b": "stale"}
    assert view.steps[0].state == "stale" and view.tree.topLevelItem(0).isExpanded()
    with qtbot.waitSignal(view.updated, timeout=20000):
        view.run_button.click()
    assert calls[-1] == ("upper", ["b"])                          # only the stale subject ran
    assert _states(view)["upper"]["b"] == "failed"
    failed = view.tree.topLevelItem(0).child(1)
    assert "cannot upper 'fail'" in failed.text(3)
    assert "b FAILED — cannot upper 'fail'" in view.log.toPlainText()
    assert view.steps[0].summary() == "1 failed · 1 done"


def test_a_farm_without_tls_is_refused_by_name_and_nothing_runs(main_window, qtbot, graph):
    """Issue 14 §2: plain tcp:// is unauthenticated (the scheduler unpickles what it is sent), so a
    run the GUI sends to such a farm is refused — in the log, the step left as it was."""
    root, calls, _params = graph
    view = main_window.panels["activity"].pipeline
    with qtbot.waitSignal(view.updated, timeout=20000):
        assert open_session(main_window, qtbot, root)
    view.select_step("upper")
    view.where.setCurrentIndex(2)
    assert view.scheduler.isVisibleTo(view)
    view.scheduler.setText("tcp://127.0.0.1:8786")
    view.run_button.click()
    qtbot.waitUntil(lambda: view.running is None, timeout=20000)
    log = view.log.toPlainText()
    assert "failed" in log and "tcp://" in log and "tls://" in log, log
    assert calls == [] and _states(view)["upper"] == {"a": "missing", "b": "missing"}
