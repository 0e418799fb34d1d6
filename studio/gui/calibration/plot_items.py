"""Small helpers the review plots share to update pyqtgraph items in place.

Each costs a layout pass or a range computation when called, so they act only when something
changed: a title or legend text set to what it already says does nothing, and a plot is ranged
once after all of its items got their data (pyqtgraph re-ranges at every ``setData`` otherwise).
"""

from __future__ import annotations

from contextlib import contextmanager


def set_title(plot, text: str, size: str) -> None:
    """``plot.setTitle`` unless it already shows ``text`` (a new title re-lays the plot out)."""
    if getattr(plot, "_studio_title", None) != (text, size):
        plot._studio_title = (text, size)
        plot.setTitle(text or None, size=size)


def set_legend_text(legend, item, text: str) -> None:
    """The legend label of ``item`` (added with a name) becomes ``text``, if it differs."""
    label = legend.getLabel(item)
    if label is not None and label.text != text:
        label.setText(text)


#: keyword arguments of every review plot's data items. pyqtgraph's ``dynamicRangeLimit`` (on by
#: default, for data far outside the view) re-computes an item's display data at every change of
#: the view's y range — for the sample and QQ scatters it rebuilt every spot at each
#: ``autoRange`` (seen by the stall profiler, tests/stall_profile.py). The review plots' values
#: are bounded (responses, code values, residuals), so the limit has nothing to guard.
ITEM = {"dynamicRangeLimit": None}

#: axis sizes (px) the review plots keep whatever their tick labels: an axis that grows to fit
#: wider labels re-lays its plot out and paints it a second time
LEFT_AXIS_W, BOTTOM_AXIS_H = 58, 36


def steady_axes(*plots) -> None:
    for plot in plots:
        plot.getAxis("left").setWidth(LEFT_AXIS_W)
        plot.getAxis("bottom").setHeight(BOTTOM_AXIS_H)


@contextmanager
def ranged_once(*plots):
    """Range ``plots`` to their data once, after the block has set every item's data, here and
    now. (Left to pyqtgraph's auto-range, the range is computed while painting, which changes
    the axes and paints the plot a second and third time: 20-40 ms more per plot.) The
    supervisor's own zoom lasts until the next camera; the plot's "A" button ranges it again."""
    for plot in plots:
        plot.disableAutoRange()
    try:
        yield
    finally:
        for plot in plots:
            plot.getViewBox().autoRange()
