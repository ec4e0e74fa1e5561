"""The figures share one style (corridor_env.figure_style): a controller keeps its colour across the
reproduction, the comparison and the sweeps, the corridor's lines and the units are drawn alike,
every time-series panel has a legend, N/A runs are left out with a word (or drawn dotted and
labelled), and multi-start colours are the controllers'."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

from corridor_env import figure_style as style
from corridor_env.evaluation import EpisodeRecord, EvaluationResult, case_of
from corridor_env.report import comparison_plot, plot_case, plot_sweep

N = 30


def _record(case, label, index=0, lat0=0.1, na=False):
    t = np.arange(N) * 0.05
    e_lat = lat0 * np.exp(-t) * (1 + 0.1 * index)
    zeros = np.zeros(N)
    return EpisodeRecord(case=case.name, label=label, index=index, seed=0, options=None, metrics={},
                         first_status="infeasible_initial_state" if na else "solved",
                         first_success=not na, infeasible_start=na, fallback_steps={}, fallback_pct=0.0,
                         action_ms=0.1, initial=(lat0, 0.0), plant={},
                         series={"t": t, "x": t, "y": e_lat, "x_ref": t, "y_ref": zeros, "e_lat": e_lat,
                                 "e_lon": 0.5 * e_lat, "e_psi": -e_lat})


@pytest.fixture
def figures(monkeypatch):
    """Every figure saved during the test (kept open for inspection)."""
    saved: list[Figure] = []
    monkeypatch.setattr(Figure, "savefig", lambda self, *a, **k: saved.append(self))
    return saved


def _lines(fig):
    return [(ax, line) for ax in fig.axes for line in ax.get_lines()]


def _colour_of(fig, label):
    found = {to_hex(line.get_color()) for _, line in _lines(fig) if line.get_label() == label}
    assert len(found) == 1, (label, found)
    return found.pop()


def _dsafe_style(fig):
    kw = style.LINES["d_safe"]
    lines = [line for _, line in _lines(fig)
             if line.get_linestyle() == kw["ls"] and to_hex(line.get_color()) == to_hex(kw["color"])]
    assert lines, "no ±d_safe line in the figure's style"
    return lines


def test_reproduce_and_compare_draw_one_controller_and_the_corridor_alike(figures, tmp_path):
    case = case_of("recovery_line", n_samples=N)
    labels = ["standard", "hard", "improved"]
    recs = [_record(case, lab, na=lab == "hard") for lab in labels]
    plot_case(case, recs, tmp_path / "a.png", labels)
    result = EvaluationResult([case], ["nmpc_standard", "nmpc_hard", "nmpc_improved"],
                              [_record(case, f"nmpc_{lab}", na=lab == "hard") for lab in labels])
    comparison_plot(result, case, tmp_path / "b.png")
    repro, comp = figures
    red = style.CONTROLLER_COLORS["improved"]
    assert _colour_of(repro, "improved") == _colour_of(comp, "nmpc_improved") == red
    assert _colour_of(repro, "standard") == _colour_of(comp, "nmpc_standard")
    _dsafe_style(repro)
    _dsafe_style(comp)
    for fig in figures:  # one unit notation: brackets
        labels_ = [ax.get_xlabel() for ax in fig.axes] + [ax.get_ylabel() for ax in fig.axes]
        assert not any(unit in text for text in labels_ for unit in ("(m)", "(s)", "(rad)")), labels_
        assert any("[m]" in text for text in labels_) and any("[s]" in text for text in labels_)


def test_every_panel_has_a_legend_and_na_runs_are_not_drawn_but_said(figures, tmp_path):
    case = case_of("recovery_line", n_samples=N)
    labels = ["standard", "hard", "improved"]
    plot_case(case, [_record(case, lab, na=lab == "hard") for lab in labels], tmp_path / "a.png", labels)
    (fig,) = figures
    for ax in fig.axes:
        assert ax.get_legend() is not None, ax.get_title()  # e_lon and e_psi panels included
        texts = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "hard" not in texts and "improved" in texts
    assert "hard" not in {line.get_label() for _, line in _lines(fig)}
    assert "not drawn, N/A" in fig._suptitle.get_text() and "hard" in fig._suptitle.get_text()


def test_the_comparison_draws_an_na_run_dotted_and_labelled(figures, tmp_path):
    case = case_of("recovery_line", n_samples=N)
    result = EvaluationResult([case], ["nmpc_hard", "nmpc_improved"],
                              [_record(case, "nmpc_hard", na=True), _record(case, "nmpc_improved")])
    comparison_plot(result, case, tmp_path / "b.png")
    (fig,) = figures
    hard = [line for _, line in _lines(fig) if line.get_label().startswith("nmpc_hard")]
    assert len(hard) == 1 and "N/A" in hard[0].get_label() and hard[0].get_linestyle() != "-"


def test_multi_start_colours_are_the_controllers_with_a_legend(figures, tmp_path):
    case = case_of("multi_ic_circle", n_samples=N)
    labels = ["standard", "hard", "improved"]
    recs = [_record(case, lab, index=i, na=lab == "hard")
            for lab in labels for i in range(len(case.episodes))]
    plot_case(case, recs, tmp_path / "m.png", labels)
    result = EvaluationResult([case], labels, recs)
    comparison_plot(result, case, tmp_path / "c.png")
    panels, overlay = figures
    for ax in panels.axes:
        data = [line for line in ax.get_lines() if len(line.get_xdata()) == N]
        title = ax.get_title()
        if title == "hard":
            assert not data and any("N/A" in t.get_text() for t in ax.texts)
            continue
        assert len(data) == len(case.episodes)
        assert {to_hex(line.get_color()) for line in data} == {style.controller_colors(labels)[title]}
    legend = [t.get_text() for lg in panels.legends for t in lg.get_texts()]
    assert any("one line per start" in t for t in legend) and any("d_safe" in t for t in legend)
    for lab in ("standard", "improved"):
        colour = style.controller_colors(labels)[lab]
        assert sum(to_hex(line.get_color()) == colour for line in overlay.axes[0].get_lines()) == \
            len(case.episodes) + 1  # each start thin, their mean thick
    assert overlay.axes[0].get_legend() is not None


def test_the_sweeps_use_the_controller_colours(figures, tmp_path):
    summary = {"mean": 0.01, "ci_low": 0.005, "ci_high": 0.02}
    metrics = ("clearance_min", "body_collision_pct", "latP95", "t_ms")
    results = [{"axis": "speed", "level": v, "label": f"{v} m/s", "condition": f"speed={v}", "controller": c,
                "metrics": {m: summary for m in metrics}}
               for v in (0.5, 1.0) for c in ("nmpc_improved", "kanayama", "mine")]
    plot_sweep(results, ["nmpc_improved", "kanayama", "mine"], tmp_path)
    axis_fig = figures[0]
    ax = axis_fig.axes[0]
    by_label = {c.get_label(): to_hex(c.lines[0].get_color()) for c in ax.containers}
    assert by_label["nmpc_improved"] == style.CONTROLLER_COLORS["improved"]
    assert by_label["kanayama"] == style.CONTROLLER_COLORS["kanayama"]
    assert by_label["mine"] not in style.CONTROLLER_COLORS.values()
    assert ax.get_legend() is not None


def test_controller_colours_are_fixed_and_distinct():
    colours = style.controller_colors(["nmpc_improved", "improved", "a", "b", "nmpc_standard"])
    assert colours["nmpc_improved"] == colours["improved"] == style.CONTROLLER_COLORS["improved"]
    assert len({colours["a"], colours["b"], colours["improved"], colours["nmpc_standard"]}) == 4
    assert len(set(style.CONTROLLER_COLORS.values())) == len(style.CONTROLLER_COLORS)
    from controllers.registry import REGISTRY

    assert all(style.controller_key(n) in style.CONTROLLER_COLORS for n in REGISTRY)


def test_the_renderer_draws_the_corridor_in_the_same_style():
    import gymnasium as gym

    import corridor_env  # noqa: F401

    env = gym.make("CorridorTracking-v0", render_mode="rgb_array", n_samples=5)
    env.reset(seed=0)
    assert env.render().ndim == 3
    renderer = env.unwrapped._renderer
    _dsafe_style(renderer.fig)
    wall = style.LINES["wall"]
    assert any(to_hex(line.get_color()) == to_hex(wall["color"]) and line.get_linestyle() == wall["ls"]
               for line in renderer.ax.get_lines())
