"""One name per concept: the table of the names a user types, as data.

Each :class:`Concept` gives the one name of a quantity or choice in every place that takes it:
the env keyword (``gym.make``), the controller keyword (``NMPCPolicy.from_env`` and
``make_controller``, which forwards to it), the settings attribute and the command-line flag.
``tests/test_vocabulary.py`` checks every entry against the code (the keyword is accepted, the
attribute exists, the flag is parsed) and that no name stands for two concepts;
``docs/generate.py`` renders the table into the reference (``reference/names.md``) with the
deprecated names of :data:`corridor_env.deprecation.ALIASES`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CONCEPTS", "Concept"]


@dataclass(frozen=True)
class Concept:
    """A concept and its name in each place (None: that place does not take it).

    ``settings``: the attribute path on :class:`controllers.nmpc_settings.NMPCSettings`
    (``solver.`` for :class:`controllers.solvers.SolverOptions`); ``cli``: ``"command --flag"``
    entries.
    """

    concept: str
    meaning: str
    env: str | None = None
    controller: str | None = None
    settings: str | None = None
    cli: tuple[str, ...] = ()


CONCEPTS: tuple[Concept, ...] = (
    Concept("scenario", "the reference path, initial state and episode length of a paper case",
            env="scenario", cli=("compare --scenarios", "delay --scenarios", "export-c --scenario")),
    Concept("episode length", "samples of an episode (the initial one included)",
            env="n_samples", cli=("reproduce --n-samples", "compare --n-samples", "robustness --n-samples",
                                  "delay --n-samples")),
    Concept("preview horizon", "reference rows after the current one in the observation (the "
            "env's; an NMPC needs at least its prediction horizon plus its compensated delay)",
            env="horizon"),
    Concept("prediction horizon N_p", "steps the NMPC predicts (default: the env's preview horizon "
            "minus the compensated delay)",
            controller="prediction_horizon", settings="prediction_horizon",
            cli=("export-c --prediction-horizon",)),
    Concept("plant input delay", "samples between a command and the plant applying it (a plant "
            "effect of the env)", env="input_delay"),
    Concept("compensated delay", "the dead time, in samples, the NMPC is told and predicts "
            "through (``\"env\"``: the env's fixed input delay)", controller="compensated_delay"),
    Concept("heading reference", "the reference heading the errors and the corridor are measured "
            "against (``\"chord\"`` or ``\"tangent\"``)", env="heading_reference",
            settings="heading_reference"),
    Concept("parameter set", "the paper's weights and penalty constants (``simulation`` or "
            "``hardware``; default: the scenario's)", env="parameter_set", settings="parameter_set"),
    Concept("observation frame", "``global`` (the NMPC's) or ``robot`` (the RL and imitation "
            "policies')", env="obs_frame"),
    Concept("variant", "the NMPC formulation (``controllers.variants.VARIANTS``)", controller="variant",
            settings="variant", cli=("export-c --variant",)),
    Concept("solver mode", "sqp, rti or ipopt (``controllers.modes.MODES``)", controller="solver",
            settings="solver.name", cli=("reproduce --solver", "compare --solver", "export-c --solver")),
    Concept("QP solver", "the QP solver of an SQP or RTI step (daqp, qrqp; default: the "
            "shooting's)", controller="qp_solver", settings="solver.qp_solver"),
    Concept("iteration limit", "most SQP iterations (or IPOPT's)", controller="max_iter",
            settings="solver.max_iter"),
    Concept("compiled solver", "the generated C solver instead of CasADi's virtual machine",
            controller="compiled", settings="solver.compiled"),
    Concept("C compiler", "the compiler of the generated solver (default: ``cc``)",
            controller="compiler", settings="solver.compiler"),
    Concept("deployment deadline", "wall-clock seconds per ``predict`` (opt-in, never in "
            "evaluation; ``\"variant\"``: the variant's)", controller="deadline_s",
            settings="solver.deadline_s"),
    Concept("RTI preparation", "``auto`` or ``manual`` (``policy.prepare()`` between samples)",
            controller="preparation", settings="solver.preparation"),
    Concept("hot start", "the DAQP working set of the previous solve", controller="hot_start",
            settings="solver.hot_start"),
    Concept("workers", "parallel processes of an evaluation or a sweep",
            cli=("reproduce --n-jobs", "compare --n-jobs", "robustness --n-jobs", "delay --n-jobs")),
    Concept("sweep backend", "where a sweep's tasks run (``loky``, ``dask``, ``ray``)",
            cli=("robustness --backend", "delay --backend")),
)
