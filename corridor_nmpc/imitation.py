"""The imitation baseline of the NMPC: DAgger on ``nmpc_improved``, checkpointed per round, export,
and validation on the RL validation draws.

::

    python -m corridor_nmpc.imitation train RUN_DIR --seed 0 [--rounds 4] [--samples-per-round 30000]
    python -m corridor_nmpc.imitation export RUN_DIR models/il_nmpc_improved/seed_0 [--round best]
    python -m corridor_nmpc.imitation validate nmpc_improved il_nmpc_improved_safe --model DIR

Algorithm (:func:`train`): round 0 is behaviour cloning on expert rollouts (β = 1); round r >= 1
runs a β-mixture with β = ``beta_decay``^r (the learner of round r - 1 acts where the expert does
not) and the expert labels every visited state (:mod:`corridor_nmpc.dagger`); the rounds' samples
are aggregated and the network is refitted from scratch on all of them
(:mod:`corridor_nmpc.imitation_fit`). Data: the training distribution
(``CorridorTrackingRandom-v0``'s draws: lines, circles, curving aisles, plant randomisation). The
budget is counted in labelled samples per round and epochs per fit, never in time. Every round's
network is scored on the fixed validation draws (``validation_episodes`` of the training
distribution, never the held-out family) by ``(share of draws with the centre past the wall
clearance, mean latP95)``, lower is better; ``export --round best`` takes the best round.

The run directory (outside the repository) holds ``config.json``, ``curve.csv``, ``curve.png``
and one ``round_RR/`` per round: ``data.npz`` (that round's samples), ``network.npz`` (the fit on
rounds 0..r), ``round.json`` (validation and times), each with a JSON record holding its SHA-256
and what it was made from. A round whose files are missing, damaged or made from other inputs is
redone from its first invalid stage (collection, fit, validation); a complete round is kept, so
``train`` resumes where it stopped and a larger ``--rounds`` extends a run. Everything is
deterministic given the seed (episode seeds, the mixture's generator, torch's seed, one thread).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import logging
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from controllers.imitation import FORMAT, ILPolicy
from corridor_env.params import ParameterTypeError, check_choice, check_integer, check_real
from corridor_nmpc.dagger import Expert, NMPCExpert, RoundData, collect_round
from corridor_nmpc.imitation_fit import fit_network

logger = logging.getLogger(__name__)

__all__ = ["DAggerConfig", "export", "load_round_network", "rounds_summary", "train", "validate",
           "validation_summary"]

CONFIG_FILE = "config.json"
CURVE_FILE = "curve.csv"
CURVE_FIGURE = "curve.png"
TRAINING_FILE = "training.json"
DATA_FILE, DATA_RECORD = "data.npz", "data.json"
NETWORK_FILE, NETWORK_RECORD = "network.npz", "network.json"
ROUND_RECORD = "round.json"
#: Checkpoint format; a record of another version is redone.
CHECKPOINT_VERSION = 1
#: Keys every checkpoint record of a stage holds (a record without one is damaged).
DATA_KEYS = ("sha256", "samples", "unlabelled", "cpu_s", "torque_limit", "plan_steps")
NETWORK_KEYS = ("sha256", "samples", "losses", "cpu_s")
ROUND_KEYS = ("round", "beta", "samples", "new_samples", "unlabelled", "loss", "collect_cpu_s", "fit_cpu_s",
              "validate_cpu_s", "validation")
#: Which round ``export`` takes: the best by validation, the last, or a round index.
ROUND_CHOICES = ("best", "final")


@dataclass(frozen=True)
class DAggerConfig:
    """The settings of one DAgger run (module doc); every field is checked (ValueError naming it).

    ``rounds`` counts round 0 (behaviour cloning); ``samples_per_round`` labelled samples are added
    per round; each fit runs ``epochs`` over the aggregate. ``n_samples``: episode length of the
    training and validation draws; ``horizon``: the observation's preview rows (the expert's N_p).
    """

    seed: int = 0
    rounds: int = 4
    samples_per_round: int = 30_000
    epochs: int = 30
    batch_size: int = 256
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    beta_decay: float = 0.5
    expert: str = "nmpc_improved"
    validation_episodes: int = 50
    n_samples: int = 631
    horizon: int = 20

    def __post_init__(self) -> None:
        check_integer("seed", self.seed, 0, 2**32 - 1)
        check_integer("rounds", self.rounds, 1, 1000)
        check_integer("samples_per_round", self.samples_per_round, 1, 10**9)
        check_integer("epochs", self.epochs, 1, 10**6)
        check_integer("batch_size", self.batch_size, 1, 10**7)
        check_real("learning_rate", self.learning_rate, 0.0, 1.0, low_open=True)
        check_real("beta_decay", self.beta_decay, 0.0, 1.0)
        check_integer("validation_episodes", self.validation_episodes, 1, 10**6)
        check_integer("n_samples", self.n_samples, 2, 10**7)
        check_integer("horizon", self.horizon, 2, 1000)
        if not isinstance(self.hidden, (tuple, list)) or not self.hidden:
            raise ParameterTypeError(f"hidden must be a non-empty sequence of layer widths, got "
                                     f"{self.hidden!r}")
        for w in self.hidden:
            check_integer("hidden", w, 1, 100_000)
        object.__setattr__(self, "hidden", tuple(int(w) for w in self.hidden))
        check_choice("activation", self.activation, ("relu", "tanh"))
        if not isinstance(self.expert, str) or not self.expert:
            raise ParameterTypeError(f"expert must be a registered controller name, got {self.expert!r}")

    def beta(self, round_index: int) -> float:
        """The mixture's probability that the expert acts in round ``round_index`` (1 in round 0)."""
        return 1.0 if round_index == 0 else float(self.beta_decay) ** round_index

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly fields."""
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DAggerConfig:
        """The inverse of :meth:`as_dict`; unknown keys are a ValueError naming them."""
        if not isinstance(d, dict):
            raise ValueError(f"config must be a JSON object, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown}; valid: {sorted(names)}")
        d = dict(d)
        if "hidden" in d and isinstance(d["hidden"], list):
            d["hidden"] = tuple(d["hidden"])
        return cls(**d)

    def digest(self) -> str:
        """SHA-256 of every field but ``rounds`` (a round depends on the others, not on how many
        follow it)."""
        d = self.as_dict()
        d.pop("rounds")
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()


# ---------------------------------------------------------------------------------- checkpoints
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


def _write_json(path: Path, obj: Any) -> None:
    _atomic_write(path, lambda p: p.write_text(json.dumps(obj, indent=2, sort_keys=True) + "\n"))


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    def write(p: Path) -> None:
        with open(p, "wb") as f:
            np.savez(f, **arrays)

    _atomic_write(path, write)


def _read_record(path: Path, required: tuple[str, ...] = (), **expected: Any) -> dict[str, Any] | None:
    """A checkpoint record, or None (with a warning) when it is missing, damaged (not JSON, or
    lacking one of the ``required`` keys), of another version, or differs from ``expected`` in one
    of its keys."""
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        logger.warning("%s is damaged (%s): the stage is redone", path, exc)
        return None
    if not isinstance(record, dict) or record.get("version") != CHECKPOINT_VERSION:
        logger.warning("%s is not a version-%d checkpoint record: the stage is redone", path,
                       CHECKPOINT_VERSION)
        return None
    missing = [k for k in required if k not in record]
    if missing:
        logger.warning("%s lacks %s (damaged): the stage is redone", path, missing)
        return None
    for key, value in expected.items():
        if record.get(key) != value:
            logger.info("%s was made from other inputs (%s): the stage is redone", path, key)
            return None
    return record


def _checked_file(path: Path, record: dict[str, Any] | None) -> str | None:
    """The file's SHA-256 when it exists and matches its record's, else None (warning)."""
    if record is None or not path.is_file():
        return None
    digest = _sha256(path)
    if digest != record.get("sha256"):
        logger.warning("%s does not match its record (damaged): the stage is redone", path)
        return None
    return digest


def _round_dir(run: Path, r: int) -> Path:
    return run / f"round_{r:02d}"


def _load_npz(path: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError, EOFError, KeyError) as exc:
        logger.warning("cannot read %s (%s): the stage is redone", path, exc)
        return None


def _network_arrays(net: Any) -> dict[str, np.ndarray]:
    layers, norm = net.arrays()
    return {**layers, **norm}


def _network_from_arrays(z: dict[str, np.ndarray], activation: str) -> Any:
    from controllers.imitation import MLP

    n = sum(1 for k in z if k.startswith("W"))
    return MLP([z[f"W{i}"] for i in range(n)], [z[f"b{i}"] for i in range(n)], z["obs_mean"], z["obs_std"],
               activation)


def load_round_network(run_dir: str | Path, round_index: int) -> Any:
    """The network (:class:`controllers.imitation.MLP`) of a completed round of a run; ValueError
    naming the file when it is missing or damaged."""
    run = Path(run_dir)
    config = _read_config(run)
    d = _round_dir(run, round_index)
    record = _read_record(d / NETWORK_RECORD, NETWORK_KEYS)
    if _checked_file(d / NETWORK_FILE, record) is None:
        raise ValueError(f"{str(d / NETWORK_FILE)!r} is missing or damaged (run train again)")
    z = _load_npz(d / NETWORK_FILE)
    if z is None:
        raise ValueError(f"cannot read {str(d / NETWORK_FILE)!r}")
    return _network_from_arrays(z, config.activation)


def _read_config(run: Path) -> DAggerConfig:
    path = run / CONFIG_FILE
    try:
        return DAggerConfig.from_dict(json.loads(path.read_text()))
    except OSError as exc:
        raise ValueError(f"run_dir {str(run)!r}: cannot read {CONFIG_FILE}: {exc}") from None
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{str(path)!r} is not a valid run configuration: {exc}") from None


# ---------------------------------------------------------------------------------- training
def _training_env(config: DAggerConfig) -> Any:
    from corridor_env.training_distribution import RandomTrackingEnv

    return RandomTrackingEnv(obs_frame="global", horizon=config.horizon, n_samples=config.n_samples)


def _warn_inside_checkout(run: Path) -> None:
    root = Path(__file__).resolve().parents[1]
    if (root / ".git").exists() and run.resolve().is_relative_to(root):
        logger.warning("run_dir %s lies inside the checkout %s; keep runs outside the repository", run, root)


def train(run_dir: str | Path, config: DAggerConfig, *, expert: Expert | None = None,
          progress: bool = True) -> list[dict[str, Any]]:
    """Run (or resume) DAgger (module doc) into ``run_dir``; returns one summary per round (the
    rows of ``curve.csv``). ``expert``: default :class:`corridor_nmpc.dagger.NMPCExpert` of
    ``config.expert``."""
    if not isinstance(config, DAggerConfig):
        raise ValueError(f"config must be a DAggerConfig, got {type(config).__name__}")
    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    _warn_inside_checkout(run)
    previous = run / CONFIG_FILE
    old: DAggerConfig | None = None
    if previous.is_file():
        try:
            old = DAggerConfig.from_dict(json.loads(previous.read_text()))
        except (OSError, TypeError, ValueError) as exc:
            logger.warning("%s is damaged (%s): rewritten; rounds are kept only if their records match",
                           previous, exc)
    if old is not None and old.digest() != config.digest():
        before = old.as_dict()
        changed = sorted(k for k, v in config.as_dict().items() if k != "rounds" and before.get(k) != v)
        raise ValueError(f"run_dir {str(run)!r} holds a run with other settings ({', '.join(changed)}); "
                         "use a new directory")
    _write_json(run / CONFIG_FILE, config.as_dict())
    expert = NMPCExpert(config.expert) if expert is None else expert
    env = _training_env(config)
    digest = config.digest()
    data: list[RoundData] = []
    data_shas: list[str] = []
    rows: list[dict[str, Any]] = []
    network: Any = None
    network_sha: str | None = None
    for r in range(config.rounds):
        d = _round_dir(run, r)
        d.mkdir(exist_ok=True)
        # ---- collection
        rec = _read_record(d / DATA_RECORD, DATA_KEYS, config=digest, learner=network_sha)
        sha = _checked_file(d / DATA_FILE, rec)
        z = _load_npz(d / DATA_FILE) if sha is not None else None
        round_data = None
        if z is not None:
            try:
                round_data = RoundData.from_arrays(z)
            except ValueError as exc:
                logger.warning("%s: %s: the collection is redone", d / DATA_FILE, exc)
        if round_data is None or rec is None:
            cpu0 = time.process_time()
            learner = None if network is None else _learner(network)
            round_data = collect_round(env, expert, learner, config.beta(r), config.samples_per_round,
                                       config.seed, r, progress)
            cpu = time.process_time() - cpu0
            _write_npz(d / DATA_FILE, round_data.arrays())
            sha = _sha256(d / DATA_FILE)
            rec = {"version": CHECKPOINT_VERSION, "config": digest, "learner": network_sha, "sha256": sha,
                   "samples": len(round_data), "unlabelled": round_data.unlabelled,
                   "episodes": round_data.episodes, "beta": config.beta(r),
                   "expert_share": float(np.mean(round_data.expert_acted)), "cpu_s": round(cpu, 2),
                   "torque_limit": _expert_limit(expert), "plan_steps": int(expert.plan_steps)}
            _write_json(d / DATA_RECORD, rec)
            logger.info("round %d: %d samples from %d episodes (beta %.3g) in %.1f CPU-s", r, len(round_data),
                        round_data.episodes, config.beta(r), cpu)
        assert sha is not None and rec is not None
        data.append(round_data)
        data_shas.append(sha)
        data_rec = rec
        # ---- fit on the aggregate
        rec = _read_record(d / NETWORK_RECORD, NETWORK_KEYS, config=digest, data=list(data_shas))
        nsha = _checked_file(d / NETWORK_FILE, rec)
        z = _load_npz(d / NETWORK_FILE) if nsha is not None else None
        network = None
        if z is not None:
            try:
                network = _network_from_arrays(z, config.activation)
            except (KeyError, ValueError) as exc:
                logger.warning("%s: %s: the fit is redone", d / NETWORK_FILE, exc)
        if network is None or rec is None:
            cpu0 = time.process_time()
            obs = np.concatenate([x.obs for x in data])
            labels = np.concatenate([x.labels for x in data])
            network, losses = fit_network(obs, labels, hidden=config.hidden, activation=config.activation,
                                          epochs=config.epochs, batch_size=config.batch_size,
                                          learning_rate=config.learning_rate,
                                          seed=_fit_seed(config.seed, r), progress=progress,
                                          desc=f"round {r} fit")
            cpu = time.process_time() - cpu0
            _write_npz(d / NETWORK_FILE, _network_arrays(network))
            nsha = _sha256(d / NETWORK_FILE)
            rec = {"version": CHECKPOINT_VERSION, "config": digest, "data": list(data_shas), "sha256": nsha,
                   "samples": len(obs), "losses": losses, "cpu_s": round(cpu, 2)}
            _write_json(d / NETWORK_RECORD, rec)
            logger.info("round %d: fitted on %d samples, loss %.4g, %.1f CPU-s", r, len(obs), losses[-1], cpu)
        assert nsha is not None and rec is not None
        network_sha = nsha
        fit_rec = rec
        # ---- validation
        rec = _read_record(d / ROUND_RECORD, ROUND_KEYS, config=digest, network=network_sha)
        if rec is not None and not _valid_summary(rec["validation"]):
            logger.warning("%s: damaged validation summary: the validation is redone", d / ROUND_RECORD)
            rec = None
        if rec is None:
            cpu0 = time.process_time()
            policy = ILPolicy(network, _meta(config, data_rec))
            records = validate(lambda env, p=policy: p.adapt_to(env), config.validation_episodes,
                               config.n_samples, config.horizon, progress=progress,
                               desc=f"round {r} validation")
            summary = validation_summary(records)
            cpu = time.process_time() - cpu0
            rec = {"version": CHECKPOINT_VERSION, "config": digest, "network": network_sha, "round": r,
                   "beta": config.beta(r), "samples": int(fit_rec["samples"]),
                   "new_samples": int(data_rec["samples"]),
                   "unlabelled": int(data_rec["unlabelled"]), "loss": float(fit_rec["losses"][-1]),
                   "collect_cpu_s": data_rec["cpu_s"], "fit_cpu_s": fit_rec["cpu_s"],
                   "validate_cpu_s": round(cpu, 2), "validation": summary}
            _write_json(d / ROUND_RECORD, rec)
            logger.info("round %d validation: latP95 mean %.4f m, %d/%d draws past the wall clearance", r,
                        summary["latP95_mean"], summary["past_wall"], summary["episodes"])
        rows.append(_curve_row(rec))
        _write_curve(run, rows)
    return rows


def _valid_summary(summary: Any) -> bool:
    keys = ("latP95_mean", "latP95_max", "past_wall", "past_wall_share", "episodes", "collision_pct_mean",
            "viol_pct_mean")
    return isinstance(summary, dict) and all(isinstance(summary.get(k), (int, float)) for k in keys)


def _fit_seed(seed: int, round_index: int) -> int:
    return int(np.random.SeedSequence([seed, round_index, 2]).generate_state(1)[0])


def _expert_limit(expert: Any) -> float:
    return float(getattr(expert, "torque_limit", 0.0))


def _learner(network: Any) -> Callable[[np.ndarray], np.ndarray]:
    def act(robot_obs: np.ndarray) -> np.ndarray:
        return network(robot_obs)[:, :2]

    return act


def _meta(config: DAggerConfig, data_rec: dict[str, Any]) -> dict[str, Any]:
    return {"format": FORMAT, "expert": config.expert, "obs_frame": "robot", "horizon": config.horizon,
            "plan_steps": int(data_rec["plan_steps"]), "torque_limit": float(data_rec["torque_limit"])}


def _curve_row(rec: dict[str, Any]) -> dict[str, Any]:
    v = rec["validation"]
    return {"round": rec["round"], "beta": rec["beta"], "samples": rec["samples"],
            "new_samples": rec["new_samples"], "unlabelled": rec["unlabelled"], "loss": rec["loss"],
            "val_latP95_mean": v["latP95_mean"], "val_latP95_max": v["latP95_max"],
            "val_past_wall_share": v["past_wall_share"], "val_collision_pct": v["collision_pct_mean"],
            "val_viol_pct": v["viol_pct_mean"], "collect_cpu_s": rec["collect_cpu_s"],
            "fit_cpu_s": rec["fit_cpu_s"], "validate_cpu_s": rec["validate_cpu_s"]}


def _score(row: dict[str, Any]) -> tuple[float, float]:
    return (float(row["val_past_wall_share"]), float(row["val_latP95_mean"]))


def _write_curve(run: Path, rows: list[dict[str, Any]]) -> None:
    import csv

    best = min(range(len(rows)), key=lambda i: _score(rows[i]))
    out = [{**row, "best": int(i == best)} for i, row in enumerate(rows)]

    def write(p: Path) -> None:
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(out[0]))
            w.writeheader()
            w.writerows(out)

    _atomic_write(run / CURVE_FILE, write)
    try:
        _plot_curve(run / CURVE_FIGURE, out)
    except Exception as exc:  # noqa: BLE001  (a figure is never worth a failed run)
        logger.warning("could not draw %s: %s", run / CURVE_FIGURE, exc)


def _plot_curve(path: Path, rows: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r["samples"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].plot(x, [r["loss"] for r in rows], "o-")
    axes[0].set_ylabel("training loss (MSE, torque / limit)")
    axes[0].set_yscale("log")
    axes[1].plot(x, [r["val_latP95_mean"] for r in rows], "o-", label="mean")
    axes[1].plot(x, [r["val_latP95_max"] for r in rows], "s--", label="max", alpha=0.6)
    axes[1].axhline(0.05, color="k", ls=":", lw=0.8, label="d_safe")
    axes[1].set_ylabel("validation latP95 [m]")
    axes[1].set_yscale("log")
    axes[1].legend(fontsize=7)
    axes[2].plot(x, [100.0 * r["val_past_wall_share"] for r in rows], "o-")
    axes[2].set_ylabel("validation draws with the centre past the wall [%]")
    for ax in axes:
        ax.set_xlabel("aggregated labelled samples")
        ax.grid(alpha=0.3)
    for r in rows:
        if r["best"]:
            axes[1].axvline(r["samples"], color="g", lw=0.8)
    fig.suptitle("DAgger on the expert, one point per round")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def rounds_summary(run_dir: str | Path) -> list[dict[str, Any]]:
    """The completed rounds of a run in order (their ``round.json``), stopping at the first
    incomplete one."""
    run = Path(run_dir)
    out = []
    r = 0
    while (_round_dir(run, r) / ROUND_RECORD).is_file():
        rec = _read_record(_round_dir(run, r) / ROUND_RECORD, ROUND_KEYS)
        if rec is None or not _valid_summary(rec["validation"]):
            break
        out.append(rec)
        r += 1
    return out


# ---------------------------------------------------------------------------------- export
def export(run_dir: str | Path, out_dir: str | Path, which: str | int = "best") -> Path:
    """Write the model directory of round ``which`` (``"best"`` by validation, ``"final"`` or an
    index) of a completed run: :meth:`controllers.imitation.ILPolicy.save`, the run's
    ``config.json``, ``curve.csv``, ``curve.png`` and a ``training.json`` summary."""
    import shutil

    run = Path(run_dir)
    config = _read_config(run)
    rounds = rounds_summary(run)
    if not rounds:
        raise ValueError(f"run_dir {str(run)!r} has no completed round (run train first)")
    rows = [_curve_row(r) for r in rounds]
    if which == "best":
        index = min(range(len(rows)), key=lambda i: _score(rows[i]))
    elif which == "final":
        index = len(rows) - 1
    elif isinstance(which, (int, np.integer)) and not isinstance(which, bool) and 0 <= which < len(rows):
        index = int(which)
    else:
        raise ValueError(f"which must be one of {ROUND_CHOICES} or a completed round index "
                         f"0..{len(rows) - 1}, got {which!r}")
    network = load_round_network(run, index)
    data_rec = _read_record(_round_dir(run, 0) / DATA_RECORD, DATA_KEYS)
    if data_rec is None:
        raise ValueError(f"{str(_round_dir(run, 0) / DATA_RECORD)!r} is missing or damaged")
    out = ILPolicy(network, _meta(config, data_rec)).save(out_dir)
    (out / CONFIG_FILE).write_text(json.dumps(config.as_dict(), indent=2) + "\n")
    for name in (CURVE_FILE, CURVE_FIGURE):
        if (run / name).is_file():
            shutil.copy2(run / name, out / name)
    chosen = rounds[index]
    summary = {
        "algorithm": "DAgger", "expert": config.expert, "round": index, "which": str(which),
        "rounds": len(rounds), "samples": chosen["samples"], "epochs": config.epochs,
        "seed": config.seed, "run_dir": str(run.resolve()), "validation": chosen["validation"],
        "selection": "lowest (share of validation draws past the wall clearance, mean latP95)",
        "cpu_s": round(sum(r["collect_cpu_s"] + r["fit_cpu_s"] for r in rounds[:index + 1]), 1),
    }
    (out / TRAINING_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    return out


# ---------------------------------------------------------------------------------- validation
def validate(policy_for_env: Callable[[Any], Any], n_episodes: int, n_samples: int = 631, horizon: int = 20,
             *, progress: bool = False, desc: str = "validation") -> list[dict[str, Any]]:
    """Run a policy on the first ``n_episodes`` validation draws of the training distribution
    (``validation_case``, full length, the global frame); ``policy_for_env(env)`` gives the policy
    for each draw's env. One record per draw: its metrics, the share of steps with a fallback and
    the wall times of ``predict`` (s)."""
    from tqdm.auto import tqdm

    from corridor_env.runner import run_episode
    from corridor_env.training_distribution import RandomTrackingEnv

    n_episodes = check_integer("n_episodes", n_episodes, 1, 10**6)
    source = RandomTrackingEnv(validation_episodes=n_episodes, terminate_lateral=None, n_samples=n_samples,
                               horizon=horizon)
    out = []
    for i in tqdm(range(n_episodes), desc=desc, disable=not progress, leave=False):
        env, seed = source.validation_case(i, obs_frame="global")
        result = run_episode(env, policy_for_env(env), seed=seed)
        infos = result.log.policy_info
        share = float(np.mean([bool(x.get("fallback")) for x in infos])) if infos else 0.0
        out.append({"index": i, "metrics": result.metrics, "fallback_share": share,
                    "sources": _sources(infos), "plant": dict(getattr(env, "plant_values", {})),
                    "predict_s": result.log.predict_time_s.tolist()})
    return out


def _sources(infos: Sequence[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for x in infos:
        key = x.get("fallback_source") or "none"
        out[key] = out.get(key, 0) + 1
    return out


def validation_summary(records: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Means over the draws of :func:`validate`: latP95 (mean, median, max), the draws with the centre past
    the wall clearance (count and share), collision and violation percentages, the fallback share
    and the wall time per ``predict`` (mean, median, p99, ms)."""
    lat = np.array([r["metrics"]["latP95"] for r in records], dtype=float)
    coll = np.array([r["metrics"]["collision_pct"] for r in records], dtype=float)
    viol = np.array([r["metrics"]["viol_pct"] for r in records], dtype=float)
    times = np.concatenate([np.asarray(r["predict_s"], dtype=float) for r in records]) * 1e3
    past = int(np.count_nonzero(coll > 0.0))
    return {"episodes": len(records), "latP95_mean": float(np.mean(lat)),
            "latP95_median": float(np.median(lat)), "latP95_max": float(np.max(lat)),
            "past_wall": past, "past_wall_share": past / len(records),
            "collision_pct_mean": float(np.mean(coll)), "viol_pct_mean": float(np.mean(viol)),
            "fallback_share": float(np.mean([r["fallback_share"] for r in records])),
            "predict_ms_mean": float(np.mean(times)), "predict_ms_median": float(np.median(times)),
            "predict_ms_p99": float(np.percentile(times, 99))}


def _named_policy(name: str, model: str | None) -> tuple[Callable[[Any], Any], dict[str, Any]]:
    """A factory that builds the controller once and reuses it on every draw (the draws share the
    robot, the parameter set and the preview; ``run_episode`` resets it), and the dict that holds
    it (``"policy"``) once built."""
    from controllers.registry import entry, make_controller

    e = entry(name)
    overrides = {"model": model} if (model is not None and e.family == "imitation") else {}
    cache: dict[str, Any] = {}

    def factory(env: Any) -> Any:
        policy = cache.get("policy")
        if policy is None:
            policy = cache["policy"] = make_controller(name, env, **overrides)
        elif hasattr(policy, "adapt_to"):
            policy.adapt_to(env)
        return policy

    return factory, cache


# ---------------------------------------------------------------------------------- command
def _parser() -> argparse.ArgumentParser:
    defaults = DAggerConfig()
    ap = argparse.ArgumentParser(prog="python -m corridor_nmpc.imitation",
                                 description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("train", help="run or resume DAgger into RUN_DIR (outside the repository)")
    t.add_argument("run_dir")
    t.add_argument("--seed", type=int, default=defaults.seed)
    t.add_argument("--rounds", type=int, default=defaults.rounds,
                   help="rounds including round 0 (behaviour cloning)")
    t.add_argument("--samples-per-round", type=int, default=defaults.samples_per_round,
                   help="labelled samples added per round (the budget)")
    t.add_argument("--epochs", type=int, default=defaults.epochs, help="epochs per fit on the aggregate")
    t.add_argument("--batch-size", type=int, default=defaults.batch_size)
    t.add_argument("--learning-rate", type=float, default=defaults.learning_rate)
    t.add_argument("--hidden", type=int, nargs="+", default=list(defaults.hidden))
    t.add_argument("--activation", default=defaults.activation, choices=("relu", "tanh"))
    t.add_argument("--beta-decay", type=float, default=defaults.beta_decay,
                   help="beta of round r >= 1 is beta_decay**r")
    t.add_argument("--expert", default=defaults.expert)
    t.add_argument("--validation-episodes", type=int, default=defaults.validation_episodes)
    t.add_argument("--n-samples", type=int, default=defaults.n_samples, help="episode length of the draws")
    t.add_argument("--no-progress", action="store_true")
    e = sub.add_parser("export", help="write the model directory of a run's round")
    e.add_argument("run_dir")
    e.add_argument("out_dir")
    e.add_argument("--round", default="best", help="best (by validation), final, or a round index")
    v = sub.add_parser("validate", help="controllers on the validation draws (never the held-out family)")
    v.add_argument("controllers", nargs="+", help="registered names or imitation model directories")
    v.add_argument("--model", default=None, help="model directory for the imitation names")
    v.add_argument("--n-episodes", type=int, default=defaults.validation_episodes)
    v.add_argument("--n-samples", type=int, default=defaults.n_samples)
    v.add_argument("--out", default=None, help="write the summaries as JSON here")
    v.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The command (module doc)."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if args.command == "train":
        config = DAggerConfig(seed=args.seed, rounds=args.rounds, samples_per_round=args.samples_per_round,
                              epochs=args.epochs, batch_size=args.batch_size,
                              learning_rate=args.learning_rate, hidden=tuple(args.hidden),
                              activation=args.activation, beta_decay=args.beta_decay, expert=args.expert,
                              validation_episodes=args.validation_episodes, n_samples=args.n_samples)
        rows = train(args.run_dir, config, progress=not args.no_progress)
        best = min(rows, key=_score)
        logger.info("done: %d rounds; best round %d (latP95 mean %.4f m, %.0f %% of draws past the wall)",
                    len(rows), best["round"], best["val_latP95_mean"], 100 * best["val_past_wall_share"])
        return 0
    if args.command == "export":
        which: str | int = int(args.round) if args.round.isdigit() else args.round
        out = export(args.run_dir, args.out_dir, which)
        logger.info("wrote %s", out)
        return 0
    summaries: dict[str, Any] = {}
    notes = []
    for name in args.controllers:
        factory, cache = _named_policy(name, args.model)
        records = validate(factory, args.n_episodes, args.n_samples, progress=not args.no_progress, desc=name)
        summaries[name] = validation_summary(records)
        summaries[name]["sources"] = _total_sources(records)
        summaries[name]["draws"] = [{"index": r["index"], "latP95": r["metrics"]["latP95"],
                                     "collision_pct": r["metrics"]["collision_pct"], "sources": r["sources"],
                                     "plant": r["plant"]} for r in records]
        stats = getattr(cache.get("policy"), "stats", None)
        if callable(stats):  # the safe variant: steps per source, the network's rejections
            counts = summaries[name]["stats"] = stats()
            notes.append(f"{name}: steps per source {counts['counts']}, network plans rejected for "
                         f"{counts['rejections']}")
    header = (f"{'controller':<26} {'latP95 mean':>11} {'median':>7} {'max':>7} {'past wall':>9} "
              f"{'coll %':>7} {'viol %':>7} {'fallback':>8} {'ms mean':>8} {'median':>7} {'p99':>7}")
    lines = [header]
    for name, s in summaries.items():
        lines.append(f"{name:<26} {s['latP95_mean']:11.4f} {s['latP95_median']:7.4f} {s['latP95_max']:7.4f} "
                     f"{s['past_wall']:>4d}/{s['episodes']:<4d} {s['collision_pct_mean']:7.2f} "
                     f"{s['viol_pct_mean']:7.2f} {100 * s['fallback_share']:7.2f}% "
                     f"{s['predict_ms_mean']:8.3f} {s['predict_ms_median']:7.3f} {s['predict_ms_p99']:7.3f}")
    sys.stdout.write("\n".join(lines + notes) + "\n")
    if args.out:
        Path(args.out).write_text(json.dumps(summaries, indent=2, default=_plain) + "\n")
    return 0


def _plain(value: Any) -> Any:
    """JSON for numpy scalars (the plant's drawn values)."""
    return value.item() if hasattr(value, "item") else str(value)


def _total_sources(records: Sequence[dict[str, Any]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in records:
        for k, v in r["sources"].items():
            out[k] = out.get(k, 0) + v
    return out


if __name__ == "__main__":
    sys.exit(main())
