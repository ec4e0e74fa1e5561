"""The one style of the project's figures: controller colours, the corridor's lines, units, N/A runs.

Every figure of ``corridor_env.report`` (the reproduction's, the comparison's, the sweeps') and the
renderer (``corridor_env.render``) draws with these: a controller keeps its colour in every figure
(:func:`controller_colors`; ``improved`` and ``nmpc_improved`` are the same controller), the aisle
walls, the ±d_safe band, the centre's wall clearance and the reference have one line style each
(:data:`LINES`, :func:`corridor_lines`), axis labels carry their unit in brackets (:func:`axis_label`),
and a run whose metrics are N/A in the paper's sense (an infeasible first step) is either left out
with a word (:func:`na_note`) or drawn in :data:`NA_LINE` with :func:`na_label`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

#: Fixed colours of the registered controllers, by :func:`controller_key` (the NMPC variants without
#: the ``nmpc_`` prefix). Other labels take :data:`EXTRA_COLORS` in the order they come.
CONTROLLER_COLORS: dict[str, str] = {
    "standard": "#1f77b4",            # blue
    "hard": "#7f7f7f",                # grey (N/A wherever it starts outside the corridor)
    "soft_fixed": "#2ca02c",          # green
    "soft_no_adaptive": "#bcbd22",    # olive
    "improved": "#d62728",            # red: the paper's controller
    "footprint": "#9467bd",           # purple
    "improved_footprint": "#e377c2",  # pink
    "improved_of": "#8c564b",         # brown
    "standard_of": "#aec7e8",         # light blue
    "kanayama": "#ff7f0e",            # orange
    "kanayama_tl": "#b8860b",         # dark goldenrod
    "rl_ppo": "#17becf",              # cyan
    "rl_ppo_lagrangian": "#0b6e79",   # dark cyan
    "rl_sac": "#98df8a",              # light green
    "il_nmpc_improved": "#c5b0d5",    # lavender
    "il_nmpc_improved_safe": "#5b3f86",  # dark purple
}
#: Colours of labels without a fixed one (user controllers, model directories, ``*_dc``), in order.
EXTRA_COLORS: tuple[str, ...] = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd",
                                 "#e6550d", "#31a354", "#756bb1", "#636363", "#6baed6", "#fd8d3c",
                                 "#74c476", "#9e9ac8", "#969696")

#: Line styles of the corridor (matplotlib keywords) and their legend labels.
LINES: dict[str, dict[str, Any]] = {
    "reference": {"color": "0.45", "ls": "-", "lw": 0.8, "label": "reference"},
    "wall": {"color": "k", "ls": "-", "lw": 1.2, "label": "aisle walls"},
    "d_safe": {"color": "g", "ls": "--", "lw": 0.9, "label": "±d_safe"},
    "wall_clearance": {"color": "k", "ls": ":", "lw": 1.0, "label": "±wall clearance (centre)"},
}
#: A controller's line: one episode, the mean over starts, and one start of a multi-start study.
RUN_LINE: dict[str, Any] = {"lw": 1.3}
START_LINE: dict[str, Any] = {"lw": 0.7, "alpha": 0.75}
#: One start where several controllers' starts share a panel (under their thick means).
OVERLAY_START_LINE: dict[str, Any] = {"lw": 0.6, "alpha": 0.3}
#: A run whose metrics are N/A (infeasible first step) where a figure still draws it (the
#: comparison, whose table shows its fallback's numbers).
NA_LINE: dict[str, Any] = {"lw": 1.0, "ls": (0, (1, 1.5))}
#: Units of the series the figures draw.
UNITS: dict[str, str] = {"t": "s", "x": "m", "y": "m", "e_lat": "m", "e_lon": "m", "e_psi": "rad"}
LEGEND_FONTSIZE = 7.5
TITLE_FONTSIZE = 9
DPI = 110


def controller_key(label: str) -> str:
    """The colour key of a label: a registered NMPC name without its ``nmpc_`` prefix (the
    reproduction labels its variants ``improved``, the comparison ``nmpc_improved``)."""
    return label.removeprefix("nmpc_")


def controller_colors(labels: Iterable[str]) -> dict[str, str]:
    """A colour per label: the fixed one of a registered controller, else the next unused of
    :data:`EXTRA_COLORS` (in the order of ``labels``; pass every label of a result so the same
    label has the same colour in each of its figures)."""
    labels = list(dict.fromkeys(labels))
    out = {lab: CONTROLLER_COLORS[controller_key(lab)] for lab in labels
           if controller_key(lab) in CONTROLLER_COLORS}
    spare = [c for c in EXTRA_COLORS if c not in out.values()]
    unknown = [lab for lab in labels if lab not in out]
    for i, lab in enumerate(unknown):
        out[lab] = spare[i % len(spare)] if spare else EXTRA_COLORS[i % len(EXTRA_COLORS)]
    return {lab: out[lab] for lab in labels}


def axis_label(name: str, unit: str | None = None) -> str:
    """``name [unit]`` (the unit of :data:`UNITS` unless given; no brackets without one)."""
    unit = UNITS.get(name) if unit is None else unit
    return f"{name} [{unit}]" if unit else name


def line(kind: str, **overrides: Any) -> dict[str, Any]:
    """Keywords of one of :data:`LINES` (``overrides`` win; ``label=None`` drops the label)."""
    kw = {**LINES[kind], **overrides}
    if kw.get("label") is None:
        kw.pop("label", None)
    return kw


def corridor_lines(ax: Any, d_safe: float, wall_clearance: float | None = None, *,
                   symmetric: bool = True, labels: bool = True) -> None:
    """±d_safe and (given) ±the centre's wall clearance as horizontal lines of an error panel
    (``symmetric=False``: the positive ones only, for magnitudes)."""
    signs = (1.0, -1.0) if symmetric else (1.0,)
    for i, s in enumerate(signs):
        for kind, value in (("d_safe", d_safe), ("wall_clearance", wall_clearance)):
            if value is None:
                continue
            text = LINES[kind]["label"] if symmetric else LINES[kind]["label"].lstrip("±")
            ax.axhline(s * value, **line(kind, label=text if labels and i == 0 else None))


def na_label(label: str) -> str:
    """Legend label of a drawn N/A run."""
    return f"{label} (N/A: infeasible first step; its fallback's run)"


def na_note(labels: Sequence[str]) -> str:
    """The word on N/A runs a figure leaves out ("" for none)."""
    if not labels:
        return ""
    return f"not drawn, N/A (infeasible first step): {', '.join(labels)}"


def legend(ax: Any, **kwargs: Any) -> Any:
    """The figures' legend (small, framed); None when the panel has nothing labelled."""
    handles, texts = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(fontsize=LEGEND_FONTSIZE, **kwargs)


__all__ = ["CONTROLLER_COLORS", "DPI", "EXTRA_COLORS", "LINES", "NA_LINE", "OVERLAY_START_LINE", "RUN_LINE",
           "START_LINE", "UNITS",
           "axis_label", "controller_colors", "controller_key", "corridor_lines", "legend", "line",
           "na_label", "na_note"]
