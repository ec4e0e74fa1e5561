"""The RL benchmark report: export a training campaign, evaluate every seed beside the NMPC family
and the classic baseline, and aggregate over seeds as rliable recommends.

``python -m corridor_nmpc.rl_report CAMPAIGN_DIR --out docs/rl`` (``corridor-nmpc rl-report``):

1. exports each finished run's best-validation checkpoint into ``models/ALGO/seed_K`` (the
   project layout, with the run's curves and provenance);
2. evaluates every seed of every algorithm, ``nmpc_improved``, ``nmpc_standard`` and
   ``kanayama_tl`` on the frozen held-out family (``heldout``), the paper suite and the curving
   aisles, each RL model on an env of its own observation layout;
3. writes ``results.json``, ``results.md`` and the performance-profile figures into ``--out``:
   per algorithm the IQM over seeds x cases with stratified-bootstrap 95 % intervals, the worst
   seed, the share of failed cases (latP95 > 0.05 m or the centre past the wall), probability of
   improvement against ``nmpc_improved`` and ``kanayama_tl``, the training budget and samples
   reached, and the validation metrics at matched sample counts;
4. rewrites the README's block between ``<!-- rl-results:start -->`` and ``<!-- rl-results:end -->``.
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

ALGOS = ("ppo", "ppo_lagrangian", "sac")
BASELINES = ("nmpc_improved", "nmpc_standard", "kanayama_tl")
SUITES = ("heldout", "paper", "aisles")
#: A case fails when its latP95 exceeds this (m) or the centre passes the wall.
FAIL_LAT_P95 = 0.05
README_START = "<!-- rl-results:start -->"
README_END = "<!-- rl-results:end -->"


def run_directory(done: Path) -> Path:
    """The zoo run directory of a campaign run's ``done.json``, always inside the run's own
    directory (so that a moved or copied campaign reads its own files): ``run_dir`` relative to
    the run, else the directory of that name under the run's ``logs/ALGO/``, else the one zoo
    run directory there. ValueError when there is none or more than one."""
    rec = json.loads(done.read_text())
    recorded = Path(rec["run_dir"])
    logs = done.parent / "logs" / rec["algo"]
    for path in ((done.parent / recorded,) if not recorded.is_absolute() else ()) + (logs / recorded.name,):
        if path.is_dir():
            return path
    found = [p for p in sorted(logs.glob("*_*")) if p.is_dir()]
    if len(found) != 1:
        raise ValueError(f"campaign run {done.parent}: {len(found)} zoo run directories under {logs} "
                         f"({rec['run_dir']} not found)")
    return found[0]


def export_campaign(campaign: str | Path, models_root: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Export every finished run of ``campaign`` (``ALGO_sK/done.json``) into
    ``models_root/ALGO/seed_K``; returns the runs' training summaries per algorithm."""
    import shutil

    from corridor_nmpc.training import export_run, plot_curves, read_curve

    out: dict[str, list[dict[str, Any]]] = {}
    done_files = sorted(Path(campaign).glob("*_s*/done.json"))
    for algo in {json.loads(d.read_text())["algo"] for d in done_files}:
        if (Path(models_root) / algo).exists():          # a new campaign replaces the algorithm's models
            shutil.rmtree(Path(models_root) / algo)
    for done in done_files:
        rec = json.loads(done.read_text())
        algo, seed = rec["algo"], int(rec["seed"])
        target = Path(models_root) / algo / f"seed_{seed}"
        run_dir = run_directory(done)
        plot_curves(run_dir, title=f"{algo} seed {seed}")
        export_run(run_dir, target, which="best")
        curve = read_curve(run_dir / "curve.csv")
        training = json.loads((target / "training.json").read_text())
        out.setdefault(algo, []).append({
            "seed": seed, "timesteps": int(curve["timesteps"][-1]), "wall_min": rec.get("wall_min"),
            "best_at_timesteps": training.get("best_at_timesteps"),
            "final_lagrange": training.get("final_lagrange"),
            "curve": {k: [float(v) for v in curve[k]] for k in
                      ("timesteps", "val_latP95_mean", "val_contact_cost", "val_return") if k in curve},
        })
    for runs in out.values():
        runs.sort(key=lambda r: r["seed"])
    return out


#: Metrics kept per case (mean over the case's episodes).
SCORE_KEYS = ("latP95", "collision_pct", "body_collision_pct", "viol_pct")


def _mean_scores(metrics: Sequence[dict[str, Any]]) -> dict[str, float]:
    """Each of :data:`SCORE_KEYS`, averaged over a case's episodes."""
    return {k: float(np.mean([float(m[k]) for m in metrics])) for k in SCORE_KEYS}


def _case_scores(result: Any, label: str, case: str) -> dict[str, float]:
    return _mean_scores([r.metrics for r in result.records(case, label)])


def _score_model(algo: str, seed: int, root: str, suites: tuple[str, ...], n_samples: int | None
                 ) -> dict[str, dict[str, dict[str, float]]]:
    """Every case of ``suites`` for one model seed, in one process: the model is loaded once, each
    episode is :func:`corridor_env.runner.run_episode` as in ``evaluate`` (same seeds, options)."""
    from controllers.rl import RLPolicy
    from corridor_env.evaluation import cases_of
    from corridor_env.runner import run_episode

    policy = RLPolicy.load(Path(root) / algo, seed=seed)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for suite in suites:
        out[suite] = {}
        for case in cases_of(suite, n_samples):
            env = case.make_env(**policy.env_kwargs)
            metrics = []
            for offset, options in case.episodes:
                policy.reset()
                res = run_episode(env, policy, seed=int(offset), options=dict(options) if options else None)
                metrics.append(res.metrics)
            env.close()
            out[suite][case.name] = _mean_scores(metrics)
    return out


def evaluate_all(models_root: str | Path, algos: dict[str, list[int]], suites: Sequence[str] = SUITES,
                 n_jobs: int = 2, n_samples: int | None = None) -> dict[str, Any]:
    """Scores ``{suite: {label: {case: {metric: value}}}}`` of every seed and baseline: the baselines
    through ``evaluate``, each RL seed in one worker (one model load for all cases)."""
    from joblib import Parallel, delayed

    from corridor_nmpc.experiments import evaluate

    suites = tuple(suites)
    jobs = [(algo, k) for algo, seeds in algos.items() for k in seeds]
    per_model = Parallel(n_jobs=n_jobs)(delayed(_score_model)(a, k, str(models_root), suites, n_samples)
                                       for a, k in jobs)
    scores: dict[str, Any] = {suite: {} for suite in suites}
    for (algo, k), res in zip(jobs, per_model, strict=True):
        for suite in suites:
            scores[suite][f"{algo}/s{k}"] = res[suite]
    for suite in suites:
        result = evaluate({name: name for name in BASELINES}, suite, n_jobs=n_jobs, n_samples=n_samples,
                          keep_series=False)
        for label in result.labels:
            scores[suite][label] = {c.name: _case_scores(result, label, c.name) for c in result.cases}
    return scores


def _matrix(scores: dict[str, Any], labels: list[str], metric: str) -> np.ndarray:
    cases = sorted(scores[labels[0]])
    return np.array([[scores[lab][c][metric] for c in cases] for lab in labels])


def aggregate(scores: dict[str, Any], algos: dict[str, list[int]], reps: int = 2000) -> dict[str, Any]:
    """Per suite and group (every algorithm, every baseline): IQM, interval, worst seed, failures,
    probability of improvement against the references."""
    from corridor_env.aggregate import iqm, probability_of_improvement, stratified_bootstrap_ci

    groups = {algo: [f"{algo}/s{k}" for k in seeds] for algo, seeds in algos.items()}
    groups.update({b: [b] for b in BASELINES})
    out: dict[str, Any] = {}
    for suite, by_label in scores.items():
        rows: dict[str, Any] = {}
        for group, labels in groups.items():
            row: dict[str, Any] = {"n_runs": len(labels)}
            for metric in ("latP95", "body_collision_pct", "collision_pct", "viol_pct"):
                m = _matrix(by_label, labels, metric)
                per_seed = [iqm(r) for r in m]
                row[metric] = {"iqm": iqm(m), "ci": list(stratified_bootstrap_ci(m, reps=reps)),
                               "worst_seed": float(max(per_seed)),
                               "worst_seed_label": labels[int(np.argmax(per_seed))]}
            lat = _matrix(by_label, labels, "latP95")
            col = _matrix(by_label, labels, "collision_pct")
            failed = (lat > FAIL_LAT_P95) | (col > 0)
            row["failed_pct"] = {"mean": float(100 * failed.mean()),
                                 "worst_seed": float(100 * failed.mean(axis=1).max())}
            row["cases_with_centre_past_wall"] = int((col > 0).any(axis=0).sum())
            row["cases_with_centre_past_wall_iqm"] = int((np.median(col, axis=0) > 0).sum())
            for ref in ("nmpc_improved", "kanayama_tl"):
                if group == ref:
                    continue
                for metric in ("latP95", "body_collision_pct"):
                    p, lo, hi = probability_of_improvement(_matrix(by_label, labels, metric),
                                                           _matrix(by_label, [ref], metric), reps=reps // 2)
                    row[f"poi_{metric}_vs_{ref}"] = [p, lo, hi]
            rows[group] = row
        out[suite] = {"n_cases": len(next(iter(by_label.values()))), "groups": rows}
    return out


def matched_samples(training: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Validation latP95 and contact cost of every run at the largest validation sample count that
    every run reached (each run's last validation at or below it)."""
    reach = [r["curve"]["timesteps"] for runs in training.values() for r in runs
             if r["curve"].get("timesteps")]
    if not reach:
        return {}
    common = int(min(max(t) for t in reach))
    out: dict[str, Any] = {"timesteps": common, "algos": {}}
    for algo, runs in training.items():
        lat, cost = [], []
        for r in runs:
            t = np.array(r["curve"]["timesteps"])
            i = int(np.flatnonzero(t <= common)[-1]) if (t <= common).any() else 0
            lat.append(r["curve"]["val_latP95_mean"][i])
            cost.append(r["curve"]["val_contact_cost"][i])
        out["algos"][algo] = {"val_latP95_mean": lat, "val_contact_cost": cost}
    return out


def _fmt(x: float, metric: str) -> str:
    return f"{x:.4f}" if metric == "latP95" else f"{x:.2f}"


def to_markdown(report: dict[str, Any]) -> str:
    """The report's tables (every number from ``report``)."""
    lines = ["# RL baselines against the NMPC family and the classic baseline", "",
             f"Budget: {report['budget']}", ""]
    lines += ["## Training runs", "", "| algorithm | seed | samples | best checkpoint at | final λ |",
              "|---|---|---|---|---|"]
    for algo, runs in report["training"].items():
        for r in runs:
            lam = "" if r.get("final_lagrange") is None else f"{r['final_lagrange']:.3f}"
            lines.append(f"| {algo} | {r['seed']} | {r['timesteps']} | {r.get('best_at_timesteps')} "
                         f"| {lam} |")
    ms = report.get("matched_samples") or {}
    if ms:
        lines += ["", f"## Validation at matched samples ({ms['timesteps']} steps, 50 validation draws)", "",
                  "| algorithm | val latP95 mean [m] per seed | val contact samples/episode per seed |",
                  "|---|---|---|"]
        for algo, v in ms["algos"].items():
            lines.append(f"| {algo} | {', '.join(f'{x:.3f}' for x in v['val_latP95_mean'])} | "
                         f"{', '.join(f'{x:.1f}' for x in v['val_contact_cost'])} |")
    for suite, agg in report["aggregate"].items():
        lines += ["", f"## Suite `{suite}` ({agg['n_cases']} cases)", "",
                  "IQM over seeds x cases [95 % stratified-bootstrap interval]; worst seed = the seed with "
                  "the highest IQM over cases; failed = latP95 > 0.05 m or the centre past the wall.", "",
                  "| controller | runs | latP95 [m] | worst seed | body contact % | worst seed "
                  "| centre past wall % "
                  "| failed cases % (worst seed) | cases with centre past wall (any seed) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for group, row in agg["groups"].items():
            lat, body, col = row["latP95"], row["body_collision_pct"], row["collision_pct"]
            lines.append(
                f"| {group} | {row['n_runs']} | {_fmt(lat['iqm'], 'latP95')} "
                f"[{_fmt(lat['ci'][0], 'latP95')}, "
                f"{_fmt(lat['ci'][1], 'latP95')}] | {_fmt(lat['worst_seed'], 'latP95')} | "
                f"{body['iqm']:.2f} [{body['ci'][0]:.2f}, {body['ci'][1]:.2f}] | {body['worst_seed']:.2f} | "
                f"{col['iqm']:.2f} | {row['failed_pct']['mean']:.1f} "
                f"({row['failed_pct']['worst_seed']:.1f}) | "
                f"{row['cases_with_centre_past_wall']} |")
        lines += ["", "Probability of improvement P(row better than reference) [95 % interval]:", "",
                  "| controller | latP95 vs nmpc_improved | body vs nmpc_improved | latP95 vs kanayama_tl "
                  "| body vs kanayama_tl |", "|---|---|---|---|---|"]
        for group, row in agg["groups"].items():
            cells = []
            for key in ("poi_latP95_vs_nmpc_improved", "poi_body_collision_pct_vs_nmpc_improved",
                        "poi_latP95_vs_kanayama_tl", "poi_body_collision_pct_vs_kanayama_tl"):
                v = row.get(key)
                cells.append("—" if v is None else f"{v[0]:.2f} [{v[1]:.2f}, {v[2]:.2f}]")
            lines.append(f"| {group} | " + " | ".join(cells) + " |")
    lines += ["", "## Targets (held-out family)", ""]
    lines += [f"- {t}" for t in report.get("targets", [])]
    return "\n".join(lines) + "\n"


def targets(agg: dict[str, Any]) -> list[str]:
    """The RL targets on the held-out family, each met or missed with its numbers."""
    if "heldout" not in agg:
        return []
    g = agg["heldout"]["groups"]
    out = []
    ref = g["nmpc_improved"]
    if "ppo_lagrangian" in g:
        lag = g["ppo_lagrangian"]
        n = lag["cases_with_centre_past_wall_iqm"]
        out.append(f"PPO-Lagrangian: cases with the centre past the wall (median over seeds > 0): {n} "
                   f"(target 0): {'met' if n == 0 else 'missed'}")
        r = lag["latP95"]["iqm"] / ref["latP95"]["iqm"]
        out.append(f"PPO-Lagrangian latP95 IQM {lag['latP95']['iqm']:.4f} m = {r:.2f}x nmpc_improved's "
                   f"{ref['latP95']['iqm']:.4f} m (target <= 1.5x): {'met' if r <= 1.5 else 'missed'}")
        b, rb = lag["body_collision_pct"]["iqm"], ref["body_collision_pct"]["iqm"]
        out.append(f"PPO-Lagrangian body contact IQM {b:.2f} % vs nmpc_improved {rb:.2f} % (target <=): "
                   f"{'met' if b <= rb else 'missed'}")
    if "ppo" in g:
        f = g["ppo"]["failed_pct"]["mean"]
        out.append(f"PPO failed cases {f:.1f} % (target <= 10 %): {'met' if f <= 10 else 'missed'}")
        if "sac" in g:
            s, p = g["sac"]["latP95"]["iqm"], g["ppo"]["latP95"]["iqm"]
            fs = g["sac"]["failed_pct"]["mean"]
            ok = s <= p and fs <= f
            out.append(f"SAC no worse than PPO: latP95 IQM {s:.4f} vs {p:.4f} m, failed {fs:.1f} vs "
                       f"{f:.1f} %: {'met' if ok else 'missed'}")
    return out


def profile_figure(scores: dict[str, Any], algos: dict[str, list[int]], out: Path, suite: str) -> Path:
    """Performance profiles of latP95 and body contact on ``suite`` (one PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from corridor_env.aggregate import performance_profile

    groups = {algo: [f"{algo}/s{k}" for k in seeds] for algo, seeds in algos.items()}
    groups.update({b: [b] for b in BASELINES})
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for metric, ax, tau, xlabel in (
            ("latP95", axes[0], np.logspace(-3.5, 1, 60), "latP95 threshold τ [m]"),
            ("body_collision_pct", axes[1], np.linspace(0, 100, 101), "body contact threshold τ [%]")):
        for group, labels in groups.items():
            prof, lo, hi = performance_profile(_matrix(scores[suite], labels, metric), tau)
            ax.plot(tau, prof, label=group)
            ax.fill_between(tau, lo, hi, alpha=0.15)
        if metric == "latP95":
            ax.set_xscale("log")
            ax.axvline(FAIL_LAT_P95, color="k", ls="--", lw=0.8)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("fraction of runs x cases with score <= τ")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Performance profiles on the {suite} suite (95 % stratified-bootstrap bands)")
    fig.tight_layout()
    path = out / f"profile_{suite}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def update_readme(readme: Path, block: str) -> None:
    """Replace the README's generated RL block (between the markers) with ``block``."""
    from corridor_env.report import replace_marked_block

    replace_marked_block(readme, "rl-results", block)


def readme_block(report: dict[str, Any]) -> str:
    """The README's headline: the held-out family's table (from ``report``), with a pointer to the
    full report (the other tables, the probabilities of improvement, the targets, the figures)."""
    md = to_markdown(report)
    if "## Suite `heldout`" not in md:
        return md
    start = md.index("## Suite `heldout`")
    end = md.index("## Suite", start + 5) if "## Suite" in md[start + 5:] else len(md)
    section = md[start:end].replace("## Suite `heldout`", "").strip()
    # the first table of the section and the line that explains it
    lines = section.splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith("|"))
    last = next((i for i in range(first, len(lines)) if not lines[i].startswith("|")), len(lines))
    caption = next((line for line in reversed(lines[:first]) if line.strip()), "")
    title = next((line for line in lines[:first] if line.strip()), "")
    return (f"Held-out family {title.strip()}: {caption.strip()} Written by `corridor-nmpc rl-report` "
            f"({report['budget']}); every table, the targets and the figures: "
            f"[docs/rl/results.md](docs/rl/results.md).\n\n" + "\n".join(lines[first:last]) + "\n")


def build(campaign: str | Path, out: str | Path, models_root: str | Path, n_jobs: int = 2,
          readme: str | Path | None = None, n_samples: int | None = None, budget: str = "",
          suites: Sequence[str] = SUITES) -> dict[str, Any]:
    """Export, evaluate, aggregate and write (see the module docstring)."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    training = export_campaign(campaign, models_root)
    algos = {a: [r["seed"] for r in runs] for a, runs in training.items()}
    scores = evaluate_all(models_root, algos, suites=suites, n_jobs=n_jobs, n_samples=n_samples)
    agg = aggregate(scores, algos)
    report = {"budget": budget, "training": training, "matched_samples": matched_samples(training),
              "aggregate": agg, "targets": targets(agg), "scores": scores}
    (out_dir / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    (out_dir / "results.md").write_text(to_markdown(report))
    for suite in scores:
        profile_figure(scores, algos, out_dir, suite)
    if readme is not None:
        update_readme(Path(readme), readme_block(report))
    return report


def main(argv: list[str] | None = None) -> int:
    """``python -m corridor_nmpc.rl_report CAMPAIGN_DIR --out DIR [--models DIR] [--readme FILE]``."""
    import argparse

    parser = argparse.ArgumentParser(prog="corridor-nmpc rl-report", description=__doc__.split("\n\n")[0])
    parser.add_argument("campaign", help="training campaign directory (ALGO_sK/done.json runs)")
    parser.add_argument("--out", required=True, help="output directory for results.md/json and figures")
    parser.add_argument("--models", default=None, help="model directory to export into (default: the "
                        "shipped models directory of a checkout)")
    parser.add_argument("--readme", default=None, help="README whose generated RL block is rewritten")
    parser.add_argument("--n-jobs", type=int, default=2, help="evaluation workers (default 2)")
    parser.add_argument("--budget", default="", help="declared training budget, quoted in the report")
    args = parser.parse_args(argv)
    if args.n_jobs < 1:
        parser.error("--n-jobs must be >= 1")
    if not Path(args.campaign).is_dir():
        parser.error(f"--campaign: {args.campaign!r} is not a directory")
    from controllers.rl import models_dir

    logging.basicConfig(level=logging.INFO)
    build(args.campaign, args.out, args.models or models_dir(), args.n_jobs, args.readme, budget=args.budget)
    return 0


if __name__ == "__main__":
    sys.exit(main())
