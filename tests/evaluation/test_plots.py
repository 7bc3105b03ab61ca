"""Experiment plots: titles and axes from the settings run, error bars inside the metric's range."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import LineCollection, PolyCollection

from vorl_trl.evaluation.plots import (
    bars_figure,
    clipped_band,
    curves_figure,
    figure_title,
    run_values,
)
from vorl_trl.evaluation.tables import RunSetting
from vorl_trl.palette import series_colour


def _setting(name, method, d_level, d_run, sr, sr_std, overlap, overlap_std):
    row = {"map_size": "16", "robots": "4", "dynamic_obstacles": str(d_run), "runs": "3"}
    agg = {"success": {"mean": sr, "std": sr_std, "ci95": sr_std},
           "overlap": {"mean": overlap, "std": overlap_std, "ci95": overlap_std}}  # fmt: skip
    return RunSetting(name, {"method": method, "D": str(d_level)}, {"method": None, "D": d_level},
                      {}, row, agg, [])  # fmt: skip


def _run():
    settings = [
        _setting("a8", "A", 8, 2, 0.9, 0.3, 0.05, 0.2),
        _setting("a32", "A", 32, 6, 0.5, 0.6, 0.10, 0.3),
        _setting("b8", "B", 8, 2, 1.0, 0.0, 0.02, 0.1),
        _setting("b32", "B", 32, 6, 0.7, 0.5, 0.30, 0.1),
    ]
    exp = {
        "name": "t", "title": "Table X: methods (40x40, 4 robots, D = 32)", "scale": 0.4,
        "axes": {"method": ["A", "B"], "D": ["8", "32"]},
        "settings": [{"setting": s.name, "overrides": [f"method={s.labels['method']}",
                                                      f"env.dynamic_obstacles={s.values['D']}"]}
                     for s in settings],
    }  # fmt: skip
    return exp, settings


def test_plots__error_bands_stop_at_the_ends_of_the_metric_range():
    lo, hi = clipped_band([0.9, 0.05], [0.3, 0.2], "sr")
    np.testing.assert_allclose([lo[0], hi[0]], [0.6, 1.0])
    assert lo[1] == 0.0  # SR cannot go below 0
    lo, hi = clipped_band([3.0], [5.0], "el")
    assert lo[0] == 0.0 and hi[0] == 8.0  # a length: [0, inf)


def test_plots__titles_and_axes_say_what_ran_not_the_presets_world():
    exp, settings = _run()
    title = figure_title(exp, settings)
    assert title.startswith("Table X: methods\n") and "40x40" not in title and "D = 32" not in title
    assert "16x16, N = 4, 3 runs, worlds scaled x0.4" in title  # D differs: it is an axis
    assert run_values(exp, settings, "D") == {"a8": 2.0, "a32": 6.0, "b8": 2.0, "b32": 6.0}
    fig = curves_figure({"metrics": ["sr"], "x": "D", "series": "method", "facet": None,
                         "band": "std"}, exp, settings)  # fmt: skip
    ax = fig.axes[0]
    assert ax.get_xlabel() == "D (as run)"
    line = ax.get_lines()[0]
    assert list(line.get_xdata()) == [2.0, 6.0]  # plotted at the D that ran
    assert line.get_color() == series_colour(0)
    for band in (c for c in ax.collections if isinstance(c, PolyCollection)):
        ys = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
        assert ys.min() >= 0.0 and ys.max() <= 1.0  # SR's band in [0, 1]


def test_plots__bar_error_bars_stay_in_range():
    exp, settings = _run()
    fig = bars_figure({"metrics": ["sr", "overlap"], "series": None, "band": "std"}, exp, settings)
    for ax, (low, high) in zip(fig.axes, [(0.0, 1.0), (0.0, 1.0)], strict=True):
        segments = [seg for c in ax.collections if isinstance(c, LineCollection)
                    for seg in c.get_segments()]  # fmt: skip
        assert segments
        ys = np.concatenate([np.asarray(seg)[:, 1] for seg in segments])
        assert ys.min() >= low and ys.max() <= high
    assert "cut to the metric's range" in fig.get_suptitle()
