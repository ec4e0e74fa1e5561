#!/usr/bin/env python
"""The hardware plant preset (corridor_env.plant.PLANT_PRESETS["hardware"]) on the paper's
hardware scenarios: the simulation (no effect), each effect of the preset alone, and the whole
preset, for the paper's hardware controllers and the offset-free improved NMPC.

    python scripts/hardware_study.py --doc docs/hardware.md --n-jobs 2

Rewrites the generated parts of ``docs/hardware.md`` (between the ``<!-- preset:begin -->`` /
``<!-- preset:end -->`` and ``<!-- tables:begin -->`` / ``<!-- tables:end -->`` markers): the preset's
values with their reasons and sources, and the tables. Conditions with a random effect run
``--n-seeds`` episodes (seeds 0..n-1; mean over them), the others one (seed 0).
"""

import argparse
import re
import sys
import time
from pathlib import Path
from typing import Any

from corridor_env.evaluation import Case
from corridor_env.plant import EFFECT_RANGES, PLANT_PRESETS
from corridor_nmpc.experiments import evaluate

SCENARIOS = ("hardware_line", "hardware_circle")
CONTROLLERS = ("nmpc_standard", "nmpc_soft_fixed", "nmpc_improved", "nmpc_improved_of")
#: The preset's effects, one group per row of the study: (label, fields, random).
GROUPS: tuple[tuple[str, tuple[str, ...], bool], ...] = (
    ("pose noise", ("noise_position", "noise_heading"), True),
    ("pose sensing delay", ("sensing_delay",), False),
    ("odometry noise", ("noise_velocity", "noise_yaw_rate"), True),
    ("input delay", ("input_delay",), False),
    ("actuator lag", ("actuator_lag",), False),
    ("torque quantisation", ("torque_quantisation",), False),
    ("torque ripple", ("torque_noise_std",), True),
    ("rolling resistance", ("rolling_resistance",), False),
    ("viscous friction", ("viscous_friction",), False),
    ("continuous plant (RK4)", ("integrator", "substeps"), False),
)
#: Reason and source (or "assumption") of each value of the preset, for docs/hardware.md.
NOTES: dict[str, tuple[str, str]] = {
    "noise_position": (
        "2D-lidar localisation against a map in an aisle: particle-filter localisation with scan "
        "matching reaches millimetres at taught-in spots and about a centimetre elsewhere; white "
        "per sample (a real localisation error is also correlated in time)",
        "Röwekämper et al., On the position accuracy of mobile robot localization based on particle "
        "filters combined with scan matching, IROS 2012; the value is an assumption within that range"),
    "noise_heading": (
        "heading of the same localisation, about 0.6°", "assumption (same source class)"),
    "sensing_delay": (
        "age of the pose when the controller uses it: a 10-20 Hz lidar scan (25-50 ms average age) "
        "plus matching and ROS 2 transport, about 0.1 s", "assumption from the scan rate"),
    "noise_velocity": (
        "v from wheel encoders differentiated over T_s: with 4096 counts per wheel turn the speed "
        "step is r 2π / 4096 / T_s = 3.1 mm/s (uniform, σ = 0.9 mm/s); doubled for slip and "
        "timing jitter", "first principles (encoder resolution an assumption)"),
    "noise_yaw_rate": (
        "omega from the same encoders ((v_r - v_l) / 2L, σ ≈ 1.6 mrad/s) or a MEMS gyro; rounded up",
        "first principles, assumption"),
    "input_delay": (
        "the command computed from the sample at t_k reaches the wheels after the solve, the ROS 2 "
        "hop and the CAN cycle (10-50 ms in total); the plant's delay is in whole samples, so one "
        "sample (50 ms, the upper end)", "assumption"),
    "actuator_lag": (
        "the drive's torque loop itself is fast (current-loop bandwidth ~1 kHz, < 1 ms), the set-point "
        "path (CAN cycle, set-point filter) adds milliseconds: a 10 ms first-order lag",
        "assumption"),
    "torque_quantisation": (
        "a CiA 402 drive takes its target torque (object 0x6071) as an INT16 in per mille of the "
        "rated torque; with a rated wheel torque of 10 N·m (twice the 5 N·m limit used) that is "
        "0.01 N·m", "CiA 402 object 0x6071 (e.g. Beckhoff AMP8000 documentation); rated torque an "
        "assumption"),
    "torque_noise_std": (
        "torque ripple and cogging of the wheel motors, typically 1-5 % of the rated torque; at the "
        "robot's speeds its frequency is near or above the 20 Hz sampling, so it is modelled as white "
        "noise held over a sample: 2 % of the 5 N·m limit", "assumption (typical datasheet range)"),
    "rolling_resistance": (
        "hard rubber or polyurethane tread on smooth concrete, handbook range about 0.005-0.02",
        "assumption within the handbook range"),
    "viscous_friction": (
        "bearings, seals and gearbox per wheel: 10 N·s/m gives 0.08 N·m at 0.08 m/s, small against "
        "the rolling resistance (0.98 N·m per wheel at 200 kg)", "assumption"),
    "integrator": (
        "the robot moves in continuous time; the NMPC keeps its Euler model [1.19]",
        "first principles"),
    "substeps": ("RK4 with 4 sub-steps per 50 ms sample", "first principles"),
}


def _value(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def preset_table() -> str:
    """The preset's values as a markdown table (generated; tests compare it with the preset)."""
    p = PLANT_PRESETS["hardware"]
    lines = ["| effect | value | unit | reason | source |", "|---|---|---|---|---|"]
    for name, (reason, source) in NOTES.items():
        unit = EFFECT_RANGES[name][2] if name in EFFECT_RANGES else ""
        lines.append(f"| `{name}` | {_value(getattr(p, name))} | {unit} | {reason} | {source} |")
    off = [n for n in ("payload_mass", "torque_bias_r", "torque_bias_l")]
    lines += ["", "Not set (0): " + ", ".join(f"`{n}`" for n in off) + " — the paper's hardware "
              "runs state no load and no slope; they are conditions of their own (the offset-free "
              "targets, docs/offset_free.md)."]
    return "\n".join(lines)


def conditions() -> list[tuple[str, dict[str, Any], bool]]:
    """(label, env keywords, random) of every condition."""
    p = PLANT_PRESETS["hardware"]
    out: list[tuple[str, dict[str, Any], bool]] = [("simulation (no effect)", {}, False)]
    for label, fields, random in GROUPS:
        out.append((label, {f: getattr(p, f) for f in fields}, random))
    out.append(("all (hardware preset)", {"plant_preset": "hardware"}, True))
    return out


METRICS = (("latP95", "latP95 [mm]", 1e3, 1), ("latMax", "latMax [mm]", 1e3, 1),
           ("psiP95", "psiP95 [mrad]", 1e3, 1), ("viol_pct", "viol %", 1.0, 1),
           ("collision_pct", "coll %", 1.0, 1), ("recovery_s", "recovery [s]", 1.0, 2),
           ("fallback_pct", "fallback %", 1.0, 1))


def _mean(values: list[Any]) -> float | None:
    if any(v is None for v in values):
        return None
    return sum(values) / len(values)


def tables(result: Any, conds: list[tuple[str, dict[str, Any], bool]], n_seeds: int) -> str:
    lines = []
    for scen in SCENARIOS:
        for name in CONTROLLERS:
            head = " | ".join(h for _, h, _, _ in METRICS)
            lines += [f"### {scen} — {name}", "", f"| condition | {head} |",
                      "|---|" + "---|" * len(METRICS)]
            for label, _, random in conds:
                recs = result.records(f"{scen} | {label}", name)
                cells = []
                for key, _, scale, dec in METRICS:
                    vals = [r.fallback_pct if key == "fallback_pct" else r.metrics.get(key) for r in recs]
                    m = _mean(vals)
                    cells.append("never" if m is None and key == "recovery_s" else
                                 "—" if m is None else f"{scale * m:.{dec}f}")
                tag = f" ({len(recs)} seeds)" if random and len(recs) > 1 else ""
                lines.append(f"| {label}{tag} | " + " | ".join(cells) + " |")
            lines.append("")
    return "\n".join(lines)


def _replace(text: str, tag: str, body: str) -> str:
    pat = re.compile(rf"(<!-- {tag}:begin -->\n).*?(<!-- {tag}:end -->)", re.S)
    if not pat.search(text):
        raise SystemExit(f"--doc: no <!-- {tag}:begin --> / <!-- {tag}:end --> markers")
    return pat.sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(2), text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--doc", type=Path, default=None,
                        help="markdown file whose generated parts are rewritten (default: stdout)")
    parser.add_argument("--n-seeds", type=int, default=3, help="seeds of the random conditions")
    parser.add_argument("--n-samples", type=int, default=None,
                        help="episode length (default: the scenarios' 1280)")
    parser.add_argument("--n-jobs", type=int, default=1, help="parallel workers")
    parser.add_argument("--preset-only", action="store_true", help="only rewrite the preset table")
    args = parser.parse_args(argv)
    if args.n_seeds < 1:
        parser.error("--n-seeds must be positive")
    text = args.doc.read_text() if args.doc is not None else None
    if args.preset_only:
        if text is None:
            sys.stdout.write(preset_table() + "\n")
            return 0
        args.doc.write_text(_replace(text, "preset", preset_table()))
        return 0
    t0 = time.perf_counter()
    conds = conditions()
    cases = []
    for scen in SCENARIOS:
        for label, kw, random in conds:
            env_kw = dict(kw)
            if args.n_samples is not None:
                env_kw["n_samples"] = args.n_samples
            n = args.n_seeds if random else 1
            cases.append(Case(f"{scen} | {label}", scen, env_kw, tuple((s, None) for s in range(n)),
                              multi=n > 1, description=f"{scen}, {label}"))
    result = evaluate({n: n for n in CONTROLLERS}, cases, n_jobs=args.n_jobs, seed=0, progress=False,
                      keep_series=False)
    cmd = "python scripts/hardware_study.py " + " ".join(argv if argv is not None else sys.argv[1:])
    body = (f"Generated by `{cmd}` ({time.perf_counter() - t0:.0f} s). Hardware parameter set, "
            "±5 N·m, 0.08 m/s, e_lat,0 = −0.08 m, "
            + (f"{args.n_samples}" if args.n_samples else "1280") + " samples. Conditions: the "
            "simulation (no effect), each effect of the preset alone at its preset value, and the "
            f"whole preset; conditions with a random effect: mean over seeds 0..{args.n_seeds - 1}. "
            "recovery: first sample back within d_safe (mean; never if any seed never re-enters).\n\n"
            + tables(result, conds, args.n_seeds))
    if text is None:
        sys.stdout.write(body + "\n")
        return 0
    text = _replace(text, "preset", preset_table())
    args.doc.write_text(_replace(text, "tables", body))
    return 0


if __name__ == "__main__":
    sys.exit(main())
