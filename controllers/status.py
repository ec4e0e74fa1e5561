"""What an NMPC step came to: :class:`Status`, the value of ``last_info["status"]``.

The status says what kind of step it was; the fields beside it in ``last_info`` say the rest:
``detail`` (the solvers' own words, in the order they ran, e.g. ``"RTI_Not_Converged (...); sqp:
Solve_Succeeded"``), ``steps`` (the steps of the chain that ran, e.g. ``("rti", "sqp")``,
``("sqp", "ipopt_retry")``, ``("ipopt_cold_start",)``), ``success``, ``fallback_source``,
``deadline_missed`` (schema: :class:`controllers.base.PolicyInfo`).
"""

from __future__ import annotations

import enum

__all__ = ["Status", "STEP_NAMES"]


class Status(str, enum.Enum):
    """The kind of an NMPC step (a ``str``: it compares and prints as its value)."""

    #: the main problem was solved (by the solver mode's steps, the cold start or the IPOPT retry)
    SOLVED = "solved"
    #: the main problem was not solved: the action is the fallback chain's (``fallback_source``)
    NOT_SOLVED = "not_solved"
    #: hard corridor: |e_lat,0| > d_safe, no input can satisfy row 0 (the paper's N/A)
    INFEASIBLE_INITIAL_STATE = "infeasible_initial_state"
    #: hard corridor: |e_lat,1| > d_safe, fixed by the measured state too
    INFEASIBLE_FIRST_PREDICTION = "infeasible_first_prediction"
    #: a non-finite observation: zero torque
    INVALID_OBSERVATION = "invalid_observation"

    def __str__(self) -> str:
        return str(self.value)


#: The names ``last_info["steps"]`` uses: a solver mode's own call (``sqp``, ``rti``, ``ipopt``),
#: SQP iterations after a real-time iteration (``sqp``), the IPOPT cold start and retry, and the
#: fallbacks of the variant's chain.
STEP_NAMES = ("precheck", "ipopt_cold_start", "sqp", "rti", "ipopt", "ipopt_retry", "soft",
              "previous_plan", "feedforward", "zero")
