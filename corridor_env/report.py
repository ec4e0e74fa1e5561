"""The one writer of result documents: evaluations, comparisons, robustness sweeps and the dead-time
study, as JSON, markdown tables and figures, from plain data.

:func:`write_evaluation` (the paper's table layout), :func:`write_comparison`, :func:`write_sweep`
and :func:`write_delay_study` write whole documents; the ``*_markdown`` and ``plot_*`` functions
are their parts. Names, units, formats and headers of the metrics come from
``corridor_env.metrics.METRICS``. This module imports no result producer (evaluation, sweep).
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from corridor_env import figure_style as style
from corridor_env.deprecation import register, warn_renamed
from corridor_env.geometry import offset_curve
from corridor_env.metrics import (
    BOUNDED_KEYS,
    METRIC_KEYS,
    METRICS,
    compared_metrics,
    display_header,
    format_metric,
    summarise,
    table_header,
)
from corridor_env.params import check_n_jobs

if TYPE_CHECKING:
    from corridor_env.evaluation import Case, EpisodeRecord, EvaluationResult

ZOOM_SAMPLES = 80  # trajectory panels show the first 4 s
#: Columns of a comparison table (``corridor_env.metrics.compared_metrics`` at import).
COMPARISON_COLUMNS: tuple[str, ...] = compared_metrics()


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _notes(entry: dict[str, Any]) -> list[str]:
    notes = []
    if entry.get("infeasible_start"):
        notes.append(f"**N/A in the paper's sense**: infeasible at the first step in "
                     f"{entry['infeasible_start']}/{entry['n_episodes']} episodes; "
                     "numbers are its fallback's")
    if entry.get("fallback_pct", 0.0) > 0:
        notes.append(f"fallback on {entry['fallback_pct']:.1f}% of steps")
    if (entry.get("collision_pct") or 0.0) > 0:
        notes.append(f"**leaves the aisle** (centre beyond the wall clearance on "
                     f"{entry['collision_pct']:.1f}% of samples)")
    if (entry.get("body_collision_pct") or 0.0) > 0:
        notes.append(f"body through a wall on {entry['body_collision_pct']:.1f}% of samples")
    if entry.get("never_recovered"):
        notes.append(f"{entry['never_recovered']}/{entry['n_episodes']} episodes never get back into "
                     "the corridor")
    return notes


def tables_markdown(result: EvaluationResult, title: str = "Evaluation",
                    columns: Sequence[str] | None = None, header: str = "") -> str:
    """One markdown table per case, a row per label.

    With ``columns=None`` the paper's metrics (``METRIC_KEYS``) and the paper's N/A rule (a row of
    N/A where the first step was infeasible), then the fallback steps under each table. With
    ``columns`` (e.g. :data:`COMPARISON_COLUMNS`) every row shows its numbers, with notes (N/A,
    fallbacks, leaving the aisle, body collisions)."""
    lines = [f"# {title}", ""]
    if header:
        lines += [header, ""]
    lines += ["Lengths in m, angles in rad; t_ms: mean solve time per step. N/A: infeasible at the first "
              "step (the hard corridor started outside it). Multi-IC rows: mean ± std (population) over "
              "the ten initial conditions. recovery: time of the first sample back within d_safe. "
              "Definitions: docs/formulation.md §6.", ""]
    tables = result.tables
    for case in result.cases:
        if case.name not in tables and columns is None:
            continue
        lines += [f"## {case.name} — {case.description}" if case.description else f"## {case.name}", ""]
        if columns is None:
            keys = METRIC_KEYS
            lines += ["| controller | " + " | ".join(table_header(k) for k in keys) + " |",
                      "|---|" + "---|" * len(keys)]
            fallbacks: dict[str, Counter[str]] = {}
            for label, metrics in tables[case.name].items():
                cells = (["N/A"] * len(keys) if metrics is None
                         else [format_metric(k, metrics.get(k)) for k in keys])
                lines.append(f"| {label} | " + " | ".join(cells) + " |")
                if metrics is not None:
                    used: Counter[str] = Counter()
                    for r in result.records(case.name, label):
                        used.update(r.fallback_steps)
                    if used:
                        fallbacks[label] = used
            if fallbacks:
                parts = [f"{lab}: " + ", ".join(f"{n} × {src}" for src, n in sorted(c.items()))
                         for lab, c in fallbacks.items()]
                lines += ["", "Fallback steps: " + "; ".join(parts)]
        else:
            keys = tuple(columns)
            lines += ["| controller | " + " | ".join(table_header(k) for k in keys) + " | notes |",
                      "|---|" + "---|" * (len(keys) + 1)]
            for label in result.labels:
                if not result.records(case.name, label):
                    continue
                entry = result.summary(case.name, label)
                cells = []
                for k in keys:
                    std = entry.get(f"{k}_std")
                    value = {"mean": entry.get(k), "std": std} if std is not None else entry.get(k)
                    cells.append(format_metric(k, value))
                lines.append(f"| {label} | " + " | ".join(cells) + " | " + "; ".join(_notes(entry)) + " |")
        lines.append("")
    return "\n".join(lines)


def _directory(out: str | Path) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"out must be a directory, got the file {str(out)!r}")
    out.mkdir(parents=True, exist_ok=True)
    return out


def write_evaluation(result: EvaluationResult, out: str | Path, *, figures: bool = True,
                     title: str = "Evaluation", columns: Sequence[str] | None = None,
                     header: str = "", n_jobs: int = 1) -> Path:
    """``tables.json``, ``tables.md``, ``runs.json`` and (``figures``) ``<case>.png`` in ``out``;
    returns ``out``.

    With ``columns`` (a comparison) ``tables.json`` holds :meth:`EvaluationResult.summaries`
    instead of the paper schema. ``n_jobs``: processes that draw the figures (joblib, as
    :func:`~corridor_env.evaluation.evaluate`; the same files as with one)."""
    n_jobs = check_n_jobs(n_jobs)
    out = _directory(out)
    tables = result.tables if columns is None else result.summaries()
    (out / "tables.json").write_text(json.dumps(tables, indent=2) + "\n")
    (out / "tables.md").write_text(tables_markdown(result, title, columns, header))
    runs = [r.to_json() for r in result.episodes]
    (out / "runs.json").write_text(json.dumps({"meta": result.meta, "runs": runs}, indent=1) + "\n")
    if figures:
        jobs = []
        for case in result.cases:
            recs = [r for r in result.episodes if r.case == case.name]
            if recs and all(r.series for r in recs):
                jobs.append((case, recs, out / f"{case.name}.png", result.labels))
        if n_jobs == 1 or len(jobs) < 2:
            for job in jobs:
                plot_case(*job)
        else:
            from joblib import Parallel, delayed

            Parallel(n_jobs=n_jobs)(delayed(plot_case)(*job) for job in jobs)
    return out


register("corridor_env.report", "save_result", "corridor_env.report.write_evaluation")


def save_result(result: EvaluationResult, out: Path, **kwargs: Any) -> Path:
    """Deprecated name of :func:`write_evaluation`."""
    warn_renamed("corridor_env.report", "save_result", "corridor_env.report.write_evaluation")
    return write_evaluation(result, out, **kwargs)


#: The note under a comparison's title (what the extra columns mean).
COMPARISON_NOTE = ("action_ms: median compute per action (NMPC solve, network inference, control law), "
                   "noisy on a shared machine. collision%: samples with the centre's |e_lat| beyond the "
                   "wall clearance (0.10 m); clearance_min / body_collision%: the rectangular body's "
                   "smallest wall distance and samples with the body through a wall.")


def write_comparison(result: EvaluationResult, out: str | Path, *, command: str = "",
                     n_jobs: int | None = None) -> Path:
    """A controller comparison: ``tables.json`` (:meth:`EvaluationResult.summaries`), ``tables.md``
    (:data:`COMPARISON_COLUMNS` with notes), ``runs.json`` and ``e_lat_<case>.png``; returns ``out``."""
    note = ""
    if command:
        note = f"Command: `{command}`  \n"
    note += f"Wall time {result.wall_time_s:.0f} s" + (f" on {n_jobs} processes. " if n_jobs else ". ")
    note += COMPARISON_NOTE
    out = write_evaluation(result, out, figures=False, title="Controller comparison",
                           columns=compared_metrics(), header=note)
    for case in result.cases:
        comparison_plot(result, case, out / f"e_lat_{case.name}.png")
    return out


def _is_na(recs: list[EpisodeRecord]) -> bool:
    """The table entry of these episodes is the paper's N/A (an infeasible first step)."""
    return any(r.infeasible_start for r in recs)


def plot_case(case: Case, records: list[EpisodeRecord], path: Path, labels: Sequence[str]) -> Path:
    """Single-episode case: the trajectory in the corridor (first seconds) and the three errors
    over time, every label overlaid. Multi-episode case: the lateral error of each start, one panel
    per label, in the label's colour. Labels whose entry is N/A (:func:`_is_na`) are not drawn; the
    figure says which (``corridor_env.figure_style``: colours, lines, units)."""
    plt = _pyplot()
    env = case.make_env()
    base = env.unwrapped
    p = base.params
    n = base.n_samples
    colors = style.controller_colors(labels)
    by = {lab: [r for r in records if r.label == lab] for lab in labels}
    by = {lab: rs for lab, rs in by.items() if rs}
    na = [lab for lab, rs in by.items() if _is_na(rs)]
    drawn = {lab: rs for lab, rs in by.items() if lab not in na}
    note = style.na_note(na)
    if case.multi:
        fig, axes = plt.subplots(1, max(len(by), 1), figsize=(4 * max(len(by), 1), 3.8), sharey=True,
                                 squeeze=False)
        for ax, (lab, rs) in zip(axes[0], by.items(), strict=True):
            ax.set_title(lab, fontsize=style.TITLE_FONTSIZE, color=colors[lab])
            ax.set_xlabel(style.axis_label("t"))
            ax.set_xlim(0, min(10.0, (n - 1) * p.dt))
            ax.grid(alpha=0.3)
            if lab in na:
                ax.text(0.5, 0.5, "N/A (infeasible first step)\nnot drawn", transform=ax.transAxes,
                        ha="center", va="center", fontsize=style.TITLE_FONTSIZE, color="0.35")
                style.corridor_lines(ax, p.d_safe, p.wall_clearance, labels=False)
                continue
            for i, r in enumerate(rs):
                ax.plot(r.series["t"], r.series["e_lat"], color=colors[lab], **style.START_LINE,
                        label=f"{lab}: one line per start" if i == 0 else None)
            style.corridor_lines(ax, p.d_safe, p.wall_clearance)
        axes[0, 0].set_ylabel(style.axis_label("e_lat"))
        lim = 2.5 * p.wall_clearance
        lo_, hi_ = axes[0, 0].get_ylim()
        axes[0, 0].set_ylim(max(lo_, -lim), min(hi_, lim))
        handles: dict[str, Any] = {}
        for ax in axes[0]:
            for h, text in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(text, h)
        if handles:
            fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=min(len(handles), 7),
                       fontsize=style.LEGEND_FONTSIZE, frameon=False)
        title = f"{case.name}: lateral error from {len(case.episodes)} starts"
        fig.suptitle(title + (f" ({note})" if note else ""), fontsize=10)
        fig.tight_layout(rect=(0, 0.08, 1, 1))
    else:
        ref_states, _ = base.reference_window(0, n)
        heading = base.error_headings(0, n)
        fig, axes = plt.subplots(2, 2, figsize=(12, 8))
        ax = axes[0, 0]
        for kind, half in (("wall", p.aisle_width / 2), ("d_safe", p.d_safe)):
            for i, off in enumerate((half, -half)):
                w = offset_curve(ref_states, heading, off)
                ax.plot(w[:, 0], w[:, 1], **style.line(kind, label=None if i else style.LINES[kind]["label"]))
        ax.plot(ref_states[:, 0], ref_states[:, 1], **style.line("reference"))
        for lab, rs in drawn.items():
            ax.plot(rs[0].series["x"], rs[0].series["y"], color=colors[lab], **style.RUN_LINE, label=lab)
        zoom = ref_states[: min(n, ZOOM_SAMPLES), :2]
        lo, hi = zoom.min(axis=0) - 0.4, zoom.max(axis=0) + 0.4
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(style.axis_label("x"))
        ax.set_ylabel(style.axis_label("y"))
        ax.set_title(f"{case.name}: first {ZOOM_SAMPLES * p.dt:.0f} s of the trajectory",
                     fontsize=style.TITLE_FONTSIZE)
        style.legend(ax, loc="best")
        for ax, key in ((axes[0, 1], "e_lat"), (axes[1, 0], "e_lon"), (axes[1, 1], "e_psi")):
            for lab, rs in drawn.items():
                ax.plot(rs[0].series["t"], rs[0].series[key], color=colors[lab], **style.RUN_LINE, label=lab)
            if key == "e_lat":
                style.corridor_lines(ax, p.d_safe, p.wall_clearance)
                lim = 2.5 * p.wall_clearance
                lo_, hi_ = ax.get_ylim()
                ax.set_ylim(max(lo_, -lim), min(hi_, lim))
            ax.set_xlabel(style.axis_label("t"))
            ax.set_ylabel(style.axis_label(key))
            ax.grid(alpha=0.3)
            style.legend(ax, loc="best")
        axes[0, 1].set_title(f"lateral error (clipped at ±{2.5 * p.wall_clearance:.2f} m)",
                             fontsize=style.TITLE_FONTSIZE)
        axes[1, 0].set_title("longitudinal error", fontsize=style.TITLE_FONTSIZE)
        axes[1, 1].set_title("heading error", fontsize=style.TITLE_FONTSIZE)
        fig.suptitle((case.description or case.name) + (f"\n{note}" if note else ""), fontsize=11)
        fig.tight_layout()
    env.close()
    fig.savefig(path, dpi=style.DPI)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- sweeps
#: Metrics of the robustness tables (``robustness.md``) and of the dead-time study's (``delay.md``).
SWEEP_TABLE_METRICS: tuple[str, ...] = ("latP95", "viol_pct", "clearance_min", "body_collision_pct",
                                        "collision_pct", "t_ms")
DELAY_TABLE_METRICS: tuple[str, ...] = ("latP95", "viol_pct", "collision_pct", "clearance_min",
                                        "body_collision_pct", "psiP95", "t_ms", "fallback_pct")


def _scale(metric: str) -> float:
    return METRICS[metric].scale if metric in METRICS else 1.0


def _signed(metric: str) -> bool:
    return metric in METRICS and not METRICS[metric].bounded


def _percent(metric: str) -> bool:
    return metric in METRICS and METRICS[metric].unit == "%"


def sweep_cell(s: dict[str, Any], metric: str) -> str:
    """``mean [low, high]`` of a :func:`corridor_env.metrics.summarise` entry, in display units."""
    if s["mean"] is None:
        return "n/a"
    m = METRICS[metric]
    text = m.display(s["mean"])
    if s.get("ci_low") is not None:
        text += f" [{m.display(s['ci_low'])}, {m.display(s['ci_high'])}]"
    if s.get("n_none"):
        text += f" ({s['n_none']} n/a)"
    return text


def sweep_markdown(results: list[dict[str, Any]], meta: dict[str, Any],
                   metrics: Sequence[str] = SWEEP_TABLE_METRICS) -> str:
    """Tables of a sweep, one per axis: mean and 95 % interval of each metric."""
    lines = ["# Robustness sweep", "", f"Command: `{meta['command']}`", "",
             f"{meta['n_ic']} seeded initial conditions per cell (e_lat,0 ~ U(±{meta['ic_range'][0]} m), "
             f"e_psi,0 ~ U(±{meta['ic_range'][1]} rad)), {meta['n_samples'] or 'the scenario'} samples "
             "per episode. Cells: mean [95 % interval]; a seeded bootstrap of the mean for the metrics "
             "bounded below (magnitudes, times, percentages: the interval stays in range), Student t "
             "for the signed clearance. The std behind the t interval is the sample std (ddof=1), not "
             "the population std of the paper tables. Lengths in mm. `t` is the controller's mean "
             "compute per step (noisy: shared machine). Plant effects: corridor_env.plant; the "
             "controllers keep the nominal model.", ""]
    axes: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        axes.setdefault(r["axis"], []).append(r)
    for axis, rows in axes.items():
        head = " | ".join(display_header(m) for m in metrics)
        lines += [f"## {axis}", "", f"| level | controller | {head} |", "|---|---|" + "---|" * len(metrics)]
        for r in sorted(rows, key=lambda r: (str(type(r["level"])), r["level"])):
            cells = [sweep_cell(r["metrics"][m], m) for m in metrics]
            lines.append(f"| {r['label']} | {r['controller']} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines) + "\n"


def plot_sweep(results: list[dict[str, Any]], controllers: Sequence[str], out: Path,
               axis_metrics: Sequence[str] = ("clearance_min", "body_collision_pct", "latP95", "t_ms"),
               heatmap_metrics: Sequence[str] = ("body_collision_pct", "clearance_min", "latP95")
               ) -> list[Path]:
    """``axis_<axis>.png`` (metric vs level per controller, 95 % intervals) and
    ``heatmap_<metric>.png`` (controller × condition)."""
    plt = _pyplot()
    written = []
    colors = style.controller_colors(controllers)
    axes: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        axes.setdefault(r["axis"], []).append(r)
    for axis, rows in axes.items():
        labels = list(dict.fromkeys(r["label"] for r in sorted(
            rows, key=lambda r: (str(type(r["level"])), r["level"]))))
        fig, axs = plt.subplots(1, len(axis_metrics), figsize=(4.3 * len(axis_metrics), 3.8), squeeze=False)
        for ax, metric in zip(axs[0], axis_metrics, strict=True):
            scale = _scale(metric)
            for i, ctrl in enumerate(controllers):
                if not any(r["controller"] == ctrl for r in rows):
                    continue  # a controller of other axes only (the *_dc ones: delay)
                by = {r["label"]: r["metrics"][metric] for r in rows if r["controller"] == ctrl}
                xs = np.arange(len(labels)) + (i - len(controllers) / 2) * 0.04
                ys = np.array([by[lab]["mean"] if lab in by and by[lab]["mean"] is not None else np.nan
                               for lab in labels], dtype=float)
                lo = np.array([by[lab].get("ci_low") if lab in by and by[lab].get("ci_low") is not None
                               else np.nan for lab in labels], dtype=float)
                hi = np.array([by[lab].get("ci_high") if lab in by and by[lab].get("ci_high") is not None
                               else np.nan for lab in labels], dtype=float)
                err = np.nan_to_num(np.vstack([ys - lo, hi - ys]), nan=0.0)
                ax.errorbar(xs, scale * ys, yerr=scale * np.clip(err, 0.0, None), marker="o", ms=3,
                            capsize=2, label=ctrl, color=colors[ctrl], lw=style.RUN_LINE["lw"])
            if _signed(metric):
                ax.axhline(0.0, **style.line("wall", label="wall (clearance 0)"))
                finite = [scale * r["metrics"][metric]["mean"] for r in rows
                          if r["metrics"][metric]["mean"] is not None]
                if finite:
                    lo_, hi_ = np.percentile(finite, [10, 100])
                    ax.set_ylim(min(lo_, 0.0) - 10.0, hi_ + 10.0)  # robust: outliers go off-scale
            ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=8)
            ax.set_title(display_header(metric), fontsize=style.TITLE_FONTSIZE + 1)
            ax.set_xlabel(f"{axis} level", fontsize=8)
            ax.grid(alpha=0.3)
        style.legend(axs[0, 0])
        fig.suptitle(f"{axis} (mean, 95 % interval; clearance axis clipped at the 10th percentile)")
        fig.tight_layout()
        p = out / f"axis_{axis}.png"
        fig.savefig(p, dpi=style.DPI)
        plt.close(fig)
        written.append(p)
    conds = list(dict.fromkeys(r["condition"] for r in results))
    for metric in heatmap_metrics:
        written.append(_heatmap(results, controllers, conds, metric, out / f"heatmap_{metric}.png"))
    return written


def _heatmap(results: list[dict[str, Any]], controllers: Sequence[str], conds: list[str], metric: str,
             path: Path) -> Path:
    """Controller × condition, annotated with the value; a diverging scale symmetric about 0 for
    clearance (red: through the wall, saturated below minus the largest clearance), a sequential
    one for the others clipped at the 90th percentile, so a few metre-scale failures do not
    flatten the millimetre differences."""
    from matplotlib.colors import TwoSlopeNorm

    plt = _pyplot()
    scale = _scale(metric)
    grid = np.full((len(controllers), len(conds)), np.nan)
    for r in results:
        mean = r["metrics"][metric]["mean"]
        if mean is not None and r["controller"] in controllers:
            grid[list(controllers).index(r["controller"]), conds.index(r["condition"])] = scale * mean
    finite = grid[np.isfinite(grid)]
    fig, ax = plt.subplots(figsize=(max(7, 0.75 * len(conds)), 0.5 * len(controllers) + 2.2))
    if finite.size:
        if _signed(metric):
            # symmetric about 0 (the wall): the positive range sets the scale, deeper wall
            # crossings saturate red and are read from the annotation
            hi = max(float(finite.max()), 1.0)
            im = ax.imshow(np.clip(grid, -hi, hi), aspect="auto", cmap="RdBu",
                           norm=TwoSlopeNorm(vcenter=0.0, vmin=-hi, vmax=hi))
        else:
            hi = max(float(np.percentile(finite, 90)), 1e-9)
            cmap = "Reds" if _percent(metric) else "viridis"
            im = ax.imshow(np.clip(grid, 0.0 if _percent(metric) else None, hi), aspect="auto",
                           cmap=cmap, vmin=0.0 if _percent(metric) else None, vmax=hi)
        fig.colorbar(im, ax=ax, label=display_header(metric) + " (colour clipped)")
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                if np.isfinite(grid[i, j]):
                    v = grid[i, j]
                    r, g, b, _ = im.cmap(im.norm(im.get_array()[i, j]))
                    ink = "k" if 0.299 * r + 0.587 * g + 0.114 * b > 0.5 else "w"  # readable on the cell
                    ax.text(j, i, f"{v:.0f}" if abs(v) >= 100 else f"{v:.1f}", ha="center", va="center",
                            fontsize=6.5, color=ink)
    ax.set_xticks(range(len(conds)), conds, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(range(len(controllers)), list(controllers), fontsize=8)
    ax.set_title(f"{display_header(metric)} (mean over the initial conditions)")
    fig.tight_layout()
    fig.savefig(path, dpi=style.DPI)
    plt.close(fig)
    return path


def comparison_plot(result: EvaluationResult, case: Case, path: Path) -> Path:
    """Lateral error over time of every label on one case; multi-IC: each start's |e_lat| as a thin
    line and their mean as a thick one, in the label's colour. A label whose entry is N/A is drawn
    dotted and says so (the comparison's table shows its fallback's numbers)."""
    plt = _pyplot()
    env = case.make_env()
    p = env.unwrapped.params
    env.close()
    colors = style.controller_colors(result.labels)
    fig, ax = plt.subplots(figsize=(9, 4.4))
    for label in result.labels:
        recs = result.records(case.name, label)
        if not recs or not recs[0].series:
            continue
        na = _is_na(recs)
        kw = {**style.RUN_LINE, **(style.NA_LINE if na else {})}
        name = style.na_label(label) if na else label
        t = recs[0].series["t"]
        if case.multi:
            for r in recs:
                ax.plot(r.series["t"], np.abs(r.series["e_lat"]), color=colors[label],
                        **{**style.OVERLAY_START_LINE, **({"ls": style.NA_LINE["ls"]} if na else {})})
            ax.plot(t, np.mean([np.abs(r.series["e_lat"]) for r in recs], axis=0), color=colors[label],
                    **{**kw, "lw": 2.0}, label=f"{name}: mean of {len(recs)} starts")
        else:
            ax.plot(t, recs[0].series["e_lat"], color=colors[label], **kw, label=name)
    style.corridor_lines(ax, p.d_safe, p.wall_clearance, symmetric=not case.multi)
    lim = 2.5 * p.wall_clearance
    ax.set_ylim(-0.005 if case.multi else -lim, 1.3 * p.wall_clearance if case.multi else lim)
    ax.set_xlabel(style.axis_label("t"))
    ax.set_ylabel(style.axis_label("|e_lat|", "m") + " (thin: each start)" if case.multi
                  else style.axis_label("e_lat"))
    top = 1.3 * p.wall_clearance if case.multi else lim
    ax.set_title(f"{case.name}: lateral error (clipped at {'' if case.multi else '±'}{top:.2f} m)",
                 fontsize=style.TITLE_FONTSIZE)
    style.legend(ax, ncol=2, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=style.DPI)
    plt.close(fig)
    return path


def write_sweep(doc: dict[str, Any], out: str | Path, *, tables_only: bool = False) -> Path:
    """A robustness sweep document (``meta``, ``conditions``, ``results``, ``episodes``):
    ``robustness.json`` (unless ``tables_only``, for a replot), ``robustness.md`` and the plots."""
    out = _directory(out)
    if not tables_only:
        (out / "robustness.json").write_text(json.dumps(doc, indent=1, default=float) + "\n")
    (out / "robustness.md").write_text(sweep_markdown(doc["results"], doc["meta"]))
    plot_sweep(doc["results"], doc["meta"]["controllers"], out)
    return out


# ---------------------------------------------------------------------------- dead-time study
def delay_markdown(doc: dict[str, Any]) -> str:
    """Tables of a dead-time study document: per scenario, one row per (variant, assumed, true)
    with mean [95 % interval] of :data:`DELAY_TABLE_METRICS` and the worst episode's clearance."""
    meta = doc["meta"]
    lines = ["# Input delay: dead-time compensation", ""]
    if meta.get("command"):
        lines += [f"Command: `{meta['command']}`", ""]
    lines += [f"{meta['n_ic']} seeded initial conditions per cell (e_lat,0 ~ U(±{meta['ic_range'][0]} m), "
              f"e_psi,0 ~ U(±{meta['ic_range'][1]} rad), the sweep's seeds), "
              + (f"{meta['n_samples']} samples per episode" if meta["n_samples"] else
                 "the scenario's full length") + ", nominal plant but for the "
              "delay. `assumed`: the delay the NMPC compensates (0: none); `true`: the plant's. Cells: "
              "mean [95 % interval] (bootstrap for the metrics bounded below, Student t for the signed "
              "clearance). `centre past wall %`: samples with the centre past the wall clearance "
              "(0.10 m); `worst`: the smallest clearance_min over the episodes. Lengths in mm.", ""]
    metrics = DELAY_TABLE_METRICS
    for scen in dict.fromkeys(c["scenario"] for c in doc["cells"]):
        head = " | ".join(display_header(m) for m in metrics)
        lines += [f"## {scen}", "", f"| variant | assumed | true | {head} | worst [mm] |",
                  "|---|---|---|" + "---|" * (len(metrics) + 1)]
        for c in (c for c in doc["cells"] if c["scenario"] == scen):
            eps = c["episodes"]
            cells = [sweep_cell(summarise((e.get(m) for e in eps), bounded=m in BOUNDED_KEYS), m)
                     for m in metrics]
            worst = min(e["clearance_min"] for e in eps)
            lines.append(f"| {c['variant']} | {c['assumed']} | {c['true']} | " + " | ".join(cells)
                         + f" | {METRICS['clearance_min'].display(worst)} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def write_delay_study(doc: dict[str, Any], out: str | Path, *, tables_only: bool = False) -> Path:
    """A dead-time study document: ``delay.json`` (unless ``tables_only``) and ``delay.md``."""
    out = _directory(out)
    if not tables_only:
        (out / "delay.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out / "delay.md").write_text(delay_markdown(doc))
    return out


def replace_marked_block(path: str | Path, name: str, block: str) -> None:
    """Replace the generated block of a document between ``<!-- NAME:start -->`` and
    ``<!-- NAME:end -->`` with ``block`` (ValueError when the markers are missing)."""
    path = Path(path)
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = path.read_text()
    if start not in text or end not in text:
        raise ValueError(f"{path} lacks the markers {start} ... {end}")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    path.write_text(f"{head}{start}\n{block.strip()}\n{end}{tail}")
