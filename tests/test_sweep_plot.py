"""The sweep plot (quadopt.sweep.plot): its lines carry the result table's values of the solved rows,
its axes the column names; drawn with matplotlib's Agg backend, no display."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from quadopt.sweep import plot  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"


def _png_size(path):
    """(width, height) in pixels from the PNG header (IHDR)."""
    head = path.read_bytes()[:24]
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


@pytest.fixture
def figures(monkeypatch):
    """The figures plot_sweep saves, kept open for a look at their axes (closed after the test)."""
    kept, save = [], plot.save_figure

    def keep(fig, path):
        kept.append(fig)
        return save(fig, path)
    monkeypatch.setattr(plot, "save_figure", keep)
    monkeypatch.setattr(plt, "close", lambda fig=None: None)  # plot_sweep closes its figure; keep it to look at
    yield kept
    monkeypatch.undo()
    for fig in kept:
        plt.close(fig)


def _grid_table():
    """A 3 x 2 grid (mass, thrust-to-weight) in a scrambled row order, one row failed, one tracked."""
    rows = []
    for r in (3.0, 2.0):
        for m in (0.40, 0.30, 0.35):
            rows.append({"vehicle.mass_kg": m, "vehicle.thrust_to_weight": r, "final_time_s": 10 * m / r, "status": "solved"})
    rows[1]["status"] = "failed"  # (0.30, 3.0): not drawn
    rows[1]["final_time_s"] = 99.0
    rows[4]["status"] = "tracked"  # a tracking row is a result too
    return pd.DataFrame(rows)


def test_a_two_parameter_grid_is_one_line_per_value_of_the_second(tmp_path, figures):
    df = _grid_table()
    out = plot.plot_sweep(df, ("vehicle.mass_kg", "vehicle.thrust_to_weight"), "final_time_s", tmp_path / "f.png",
                          title="hop: final_time_s")
    assert out == tmp_path / "f.png" and out.read_bytes().startswith(PNG)
    assert _png_size(out) == (660, 440)  # 6 x 4 in at save_figure's 110 dpi
    (fig,) = figures
    (ax,) = fig.axes[:1]
    assert len([a for a in fig.axes if a.lines]) == 1
    assert ax.get_xlabel() == "vehicle.mass_kg" and ax.get_ylabel() == "final_time_s"
    assert [t.get_text() for t in fig.texts] == ["hop: final_time_s"]  # the suptitle
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"vehicle.thrust_to_weight = 2", "vehicle.thrust_to_weight = 3"}
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["vehicle.thrust_to_weight = 2",
                                                                   "vehicle.thrust_to_weight = 3"]
    assert {t.get_fontsize() for t in ax.get_legend().get_texts()} == {8.0}  # small: it must not hide the lines
    two, three = lines["vehicle.thrust_to_weight = 2"], lines["vehicle.thrust_to_weight = 3"]
    np.testing.assert_array_equal(two.get_xdata(), [0.30, 0.35, 0.40])  # sorted by mass, a line from left to right
    np.testing.assert_allclose(two.get_ydata(), [1.5, 1.75, 2.0], rtol=1e-15)
    np.testing.assert_array_equal(three.get_xdata(), [0.35, 0.40])  # the failed (0.30, 3.0) row is left out
    np.testing.assert_allclose(three.get_ydata(), [3.5 / 3, 4.0 / 3], rtol=1e-15)
    for line in (two, three):
        assert line.get_marker() == "o" and line.get_linestyle() == "-"
    assert ax.get_xgridlines()[0].get_visible() and ax.get_ygridlines()[0].get_visible()
    assert ax.get_xgridlines()[0].get_alpha() == 0.3


def test_a_legend_value_has_four_significant_digits(tmp_path, figures):
    df = pd.DataFrame({"a": [1.0, 2.0], "b": [0.123456, 0.123456], "y": [1.0, 2.0], "status": "solved"})
    plot.plot_sweep(df, ("a", "b"), "y", tmp_path / "f.png")
    assert [line.get_label() for line in figures[0].axes[0].get_lines()] == ["b = 0.1235"]
    assert [t.get_text() for t in figures[0].texts] == ["y"]  # no title: the output names the figure


def test_random_samples_are_one_scatter_panel_per_parameter(tmp_path, figures):
    rng = np.random.default_rng(0)
    df = pd.DataFrame({"vehicle.mass_kg": rng.uniform(0.3, 0.4, 8), "vehicle.thrust_to_weight": rng.uniform(2, 3, 8)})
    df["energy_J"] = 100 * df["vehicle.mass_kg"] + df["vehicle.thrust_to_weight"]
    df["status"] = ["solved"] * 7 + ["error"]
    plot.plot_sweep(df, ("vehicle.mass_kg", "vehicle.thrust_to_weight"), "energy_J", tmp_path / "e.png", grid=False)
    (fig,) = figures
    assert len(fig.axes) == 2 and tuple(fig.get_size_inches()) == (8.0, 3.6)
    solved = df.iloc[:7]
    for ax, p in zip(fig.axes, ("vehicle.mass_kg", "vehicle.thrust_to_weight")):
        (line,) = ax.get_lines()
        assert ax.get_xlabel() == p and ax.get_ylabel() == "energy_J"
        np.testing.assert_array_equal(line.get_xdata(), solved[p])  # the samples as they are: no order
        np.testing.assert_array_equal(line.get_ydata(), solved["energy_J"])
        assert line.get_marker() == "o" and line.get_linestyle() == "None" and line.get_markersize() == 4
        assert ax.get_xgridlines()[0].get_visible()


def test_one_parameter_is_one_line_and_three_are_three_panels(tmp_path, figures):
    df = pd.DataFrame({"problem.time_fixed_s": [2.0, 3.0, 4.0], "energy_J": [9.0, 6.0, 5.0]})  # no status: all drawn
    plot.plot_sweep(df, ("problem.time_fixed_s",), "energy_J", tmp_path / "one.png")  # a grid
    (ax,) = figures[0].axes
    (line,) = ax.get_lines()
    assert line.get_marker() == "o" and line.get_linestyle() == "-"  # a curve over one parameter
    np.testing.assert_array_equal(line.get_xdata(), [2.0, 3.0, 4.0])
    np.testing.assert_array_equal(line.get_ydata(), [9.0, 6.0, 5.0])
    assert ax.get_xlabel() == "problem.time_fixed_s" and ax.get_ylabel() == "energy_J"
    three = pd.DataFrame({"a": [1.0, 2.0], "b": [3.0, 4.0], "c": [5.0, 6.0], "y": [7.0, 8.0], "status": "solved"})
    plot.plot_sweep(three, ("a", "b", "c"), "y", tmp_path / "three.svg")
    fig = figures[1]
    assert [a.get_xlabel() for a in fig.axes] == ["a", "b", "c"] and tuple(fig.get_size_inches()) == (12.0, 3.6)
    for ax, p in zip(fig.axes, "abc"):
        np.testing.assert_array_equal(ax.get_lines()[0].get_xdata(), three[p])
        assert ax.get_lines()[0].get_linestyle() == "None"
    assert (tmp_path / "three.svg").read_text().lstrip().startswith("<?xml")  # the suffix names the format


def test_the_figure_is_closed_after_saving(tmp_path):
    df = pd.DataFrame({"a": [1.0, 2.0], "y": [3.0, 4.0]})
    before = plt.get_fignums()
    plot.plot_sweep(df, ("a",), "y", tmp_path / "f.png")
    assert plt.get_fignums() == before  # a sweep of many plots leaks no figures
