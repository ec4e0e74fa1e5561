"""The NMPC variants as data: one :class:`Variant` record per variant, in :data:`VARIANTS`.

A record says everything the problem builder (:class:`controllers.nlp.NLPProblem`), the settings
(:mod:`controllers.nmpc_settings`) and the policy (:class:`controllers.nmpc.NMPCPolicy`) need to
know about a variant: which corridor rows (centre line [2.5]/[2.10], body rows), which slacks,
which slack penalty [2.11-2.13] (a key of the paper parameter set or explicit constants), paper or
extra, its deployment deadline and its fallback chain. Adding a variant is adding a record (the
paper's five are docs/formulation.md §4, the extras §7). The names are also listed, without the
records, in :data:`corridor_env.costs.VARIANT_NAMES` (the env layer does not import
``controllers``; a test keeps the two equal).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from controllers.solvers import DEADLINE_FRACTION, SHOOTING, TERMINATIONS
from corridor_env.costs import SlackPenalty
from corridor_env.params import is_integer, is_real

__all__ = ["BodyRows", "CentreRows", "Fallback", "Variant", "VARIANTS", "VARIANT_NAMES", "PAPER_VARIANTS",
           "EXTRA_VARIANTS", "SOFT_VARIANTS", "get_variant"]


#: ``improved_footprint``: the body rows' bound is the wall itself, W_aisle/2 - BODY_MARGIN (m).
BODY_MARGIN = 0.0
#: ``improved_footprint``: linear weight of the body slack (an exact penalty, controllers.nlp).
BODY_LAMBDA_LIN = 1e6
#: ``improved_footprint``: body points per long edge between the corners (0.3 m apart on 1.2 m).
BODY_EDGE_POINTS = 3


class CentreRows(enum.Enum):
    """Rows on the centre's lateral error e_lat,i against the chord [2.6-2.7]."""

    NONE = "none"  #: no corridor rows (``standard``)
    HARD = "hard"  #: ``|e_lat,i| <= d_safe`` [2.5], i = 2..N-1 (rows 0, 1 are fixed by the state)
    SOFT = "soft"  #: ``|e_lat,i| <= d_safe + S_i`` [2.10], i = 0..N-1


class Fallback(enum.Enum):
    """Steps of the fallback chain of a failed solve (docs in :mod:`controllers.nmpc`)."""

    IPOPT_RETRY = "ipopt"              #: a failed SQP/RTI step solved again by IPOPT, same NLP
    FALLBACK_VARIANT = "soft"          #: the problem of :attr:`Variant.fallback_variant`
    PREVIOUS_PLAN = "previous_plan"    #: the previous successful plan's input for this step
    FEEDFORWARD = "feedforward"        #: the reference feed-forward torque tau_ref,0


@dataclass(frozen=True)
class BodyRows:
    """Body rows (beyond the paper, docs/formulation.md §7): per step the largest offset of the
    body's left points towards the left wall and of its right points towards the right wall,
    bounded by ``W_aisle/2 - margin`` (+ a slack).

    Attributes:
        edge_points: body points per long edge between the corners (0: corners only).
        margin: the bound's distance from the wall (m); None: the env's ``d_margin``
            (``params.safety_margin``).
        own_slack: True: the rows have their own slack ``S_body,i`` (penalty below); False: they
            share the centre slack ``S_i`` (the variant then has no centre rows).
        lambda_lin: linear weight of the ``S_body`` penalty (the variant's penalty with this
            ``lambda_lin``); only with ``own_slack``.
    """

    edge_points: int = 0
    margin: float | None = None
    own_slack: bool = False
    lambda_lin: float | None = None

    def __post_init__(self) -> None:
        if not is_integer(self.edge_points) or self.edge_points < 0:
            raise ValueError(f"edge_points must be a non-negative integer, got {self.edge_points!r}")
        if self.margin is not None and (not is_real(self.margin) or not math.isfinite(self.margin)):
            raise ValueError(f"margin must be a finite number or None, got {self.margin!r}")
        if not isinstance(self.own_slack, bool):
            raise ValueError(f"own_slack must be True or False, got {self.own_slack!r}")
        if (self.lambda_lin is None) == self.own_slack:
            raise ValueError("lambda_lin must be given exactly for body rows with their own slack")
        if self.lambda_lin is not None and (not is_real(self.lambda_lin) or self.lambda_lin < 0
                                            or not math.isfinite(self.lambda_lin)):
            raise ValueError(f"lambda_lin must be finite and non-negative, got {self.lambda_lin!r}")


_DEFAULT_CHAIN = (Fallback.IPOPT_RETRY, Fallback.PREVIOUS_PLAN, Fallback.FEEDFORWARD)


@dataclass(frozen=True)
class Variant:
    """One NMPC variant.

    Attributes:
        name: the variant's name (``nmpc_<name>`` in the controller registry).
        centre: the centre-line corridor rows (:class:`CentreRows`).
        body: body rows, or None.
        penalty: slack penalty of ``S_i``: the key of the paper parameter set's penalty
            (``"improved"``: that set's constants, which differ between the simulation and the
            hardware set), explicit :class:`~corridor_env.costs.SlackPenalty` constants, or None
            for a variant without slack.
        paper: True for the paper's variants, False for the extras.
        deadline_fraction: deployment deadline per step as a fraction of T_s (applied only when
            a deployment deadline is asked for, ``deadline_s="variant"``; never in evaluation); None:
            no default deployment deadline.
        precheck_fixed_rows: check the hard rows i = 0, 1 (fixed by the measured state) before
            solving and report the paper's infeasible statuses (``hard``).
        fallback_variant: the variant whose problem is solved when this one is infeasible or
            failed (``Fallback.FALLBACK_VARIANT`` in the chain), or None.
        fallbacks: the fallback chain, in order (:class:`Fallback`).
        shooting: the default transcription (``"single"`` or ``"multiple"``,
            ``NMPCSettings.shooting``; the ``shooting`` override replaces it). Both are NLPs of
            the same optimal-control problem; the body-row variants use multiple shooting, where
            each body row depends on its own predicted state only (in single shooting on every
            earlier input, which makes their derivatives too large to compile,
            ``controllers.nlp``).
        termination: the default ``sqp`` termination (``"sqpmethod"`` or ``"kkt"``,
            ``controllers.solvers``; the ``termination`` override replaces it). The body-row
            variants stop on the scaled KKT test: their exact penalty's large multipliers keep
            sqpmethod's unscaled test from ever passing on the steps where a body row is active.
        blocks: further constraint blocks, as factories of
            :class:`controllers.constraints.ConstraintBlock` (called once per NLP), after the
            centre and body rows (CONTRIBUTING.md, "Add a constraint block").
        doc: one line for listings.
    """

    name: str
    centre: CentreRows
    body: BodyRows | None = None
    penalty: str | SlackPenalty | None = None
    paper: bool = False
    deadline_fraction: float | None = DEADLINE_FRACTION
    precheck_fixed_rows: bool = False
    fallback_variant: str | None = None
    fallbacks: tuple[Fallback, ...] = _DEFAULT_CHAIN
    shooting: str = "single"
    termination: str = "sqpmethod"
    blocks: tuple[Callable[[], Any], ...] = ()
    doc: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"name must be an identifier, got {self.name!r}")
        if not isinstance(self.centre, CentreRows):
            raise ValueError(f"centre must be a CentreRows, got {self.centre!r}")
        if self.body is not None and not isinstance(self.body, BodyRows):
            raise ValueError(f"body must be a BodyRows or None, got {self.body!r}")
        if self.body is not None and self.centre is CentreRows.HARD:
            raise ValueError("body rows need a slack: not with hard centre rows")
        if self.body is not None and not self.body.own_slack and self.centre is not CentreRows.NONE:
            raise ValueError("body rows sharing the centre slack replace the centre rows "
                             "(centre=CentreRows.NONE)")
        if (self.penalty is None) == self.has_slack:
            raise ValueError(f"penalty must be given exactly for a variant with slacks; "
                             f"variant {self.name!r} got penalty={self.penalty!r}")
        if self.penalty is not None and not isinstance(self.penalty, (str, SlackPenalty)):
            raise ValueError(f"penalty must be a parameter-set key, a SlackPenalty or None, "
                             f"got {self.penalty!r}")
        if self.deadline_fraction is not None and (not is_real(self.deadline_fraction)
                                                   or not 0 < self.deadline_fraction):
            raise ValueError(f"deadline_fraction must be positive or None, got {self.deadline_fraction!r}")
        if self.precheck_fixed_rows and self.centre is not CentreRows.HARD:
            raise ValueError("precheck_fixed_rows applies to hard centre rows only")
        if not all(isinstance(f, Fallback) for f in self.fallbacks):
            raise ValueError(f"fallbacks must be Fallback members, got {self.fallbacks!r}")
        if self.shooting not in SHOOTING:
            raise ValueError(f"shooting must be one of {SHOOTING}, got {self.shooting!r}")
        if self.termination not in TERMINATIONS:
            raise ValueError(f"termination must be one of {TERMINATIONS}, got {self.termination!r}")
        if not isinstance(self.blocks, tuple) or not all(callable(b) for b in self.blocks):
            raise ValueError(f"blocks must be a tuple of constraint-block factories, got {self.blocks!r}")
        if (self.fallback_variant is None) == (Fallback.FALLBACK_VARIANT in self.fallbacks):
            raise ValueError("fallback_variant must be given exactly when the chain has "
                             "Fallback.FALLBACK_VARIANT")

    @property
    def has_slack(self) -> bool:
        """True when the NLP has the slack block ``S_i`` (soft centre rows, or body rows sharing it)."""
        return self.centre is CentreRows.SOFT or (self.body is not None and not self.body.own_slack)

    @property
    def has_body_slack(self) -> bool:
        """True when the NLP has the body slack block ``S_body,i``."""
        return self.body is not None and self.body.own_slack

    @property
    def has_corridor(self) -> bool:
        """True when the NLP has corridor rows of any kind."""
        return self.centre is not CentreRows.NONE or self.body is not None or bool(self.blocks)


#: The paper's five variants (docs/formulation.md §4), then the extras (§7).
_RECORDS = (
    Variant("standard", CentreRows.NONE, paper=True, doc="tracking cost only, no corridor"),
    Variant("hard", CentreRows.HARD, paper=True, precheck_fixed_rows=True,
            fallback_variant="improved",
            fallbacks=(Fallback.IPOPT_RETRY, Fallback.FALLBACK_VARIANT, Fallback.PREVIOUS_PLAN,
                       Fallback.FEEDFORWARD),
            doc="hard corridor [2.5]; infeasible or failed: the improved soft problem"),
    Variant("soft_fixed", CentreRows.SOFT, penalty="soft_fixed", paper=True,
            doc="soft corridor [2.10], quadratic penalty"),
    Variant("soft_no_adaptive", CentreRows.SOFT, penalty="soft_no_adaptive", paper=True,
            doc="soft corridor, linear + quadratic penalty"),
    Variant("improved", CentreRows.SOFT, penalty="improved", paper=True,
            doc="soft corridor, linear + quadratic + cubic penalty [2.11-2.13]"),
    Variant("footprint", CentreRows.NONE, body=BodyRows(edge_points=0, margin=None),
            penalty="improved", deadline_fraction=None, shooting="multiple", termination="kkt",
            doc="body corners against W_aisle/2 - d_margin + S_i in place of the centre corridor"),
    Variant("improved_footprint", CentreRows.SOFT,
            body=BodyRows(edge_points=BODY_EDGE_POINTS, margin=BODY_MARGIN, own_slack=True,
                         lambda_lin=BODY_LAMBDA_LIN),
            penalty="improved", shooting="multiple", termination="kkt",
            doc="improved centre corridor and body rows against the walls (exact penalty)"),
)

#: Every NMPC variant's record by name, the paper's five first.
VARIANTS: Mapping[str, Variant] = MappingProxyType({v.name: v for v in _RECORDS})
#: Every NMPC variant's name (:data:`corridor_env.costs.VARIANT_NAMES` in the env layer).
VARIANT_NAMES: tuple[str, ...] = tuple(VARIANTS)
PAPER_VARIANTS: tuple[str, ...] = tuple(v.name for v in _RECORDS if v.paper)
EXTRA_VARIANTS: tuple[str, ...] = tuple(v.name for v in _RECORDS if not v.paper)
#: The paper's variants with a slack-softened centre corridor.
SOFT_VARIANTS: tuple[str, ...] = tuple(v.name for v in _RECORDS if v.paper and v.has_slack)


def get_variant(variant: str | Variant) -> Variant:
    """The record of a variant name (a :class:`Variant` passes unchanged); ValueError naming
    ``variant`` for an unknown name."""
    if isinstance(variant, Variant):
        return variant
    if isinstance(variant, str) and variant in VARIANTS:
        return VARIANTS[variant]
    raise ValueError(f"variant must be one of {tuple(VARIANTS)} or a Variant record, got {variant!r}")
