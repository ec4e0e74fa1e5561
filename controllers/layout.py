"""Named layouts of the NMPC's vectors: the runtime parameters ``theta``, the decision vector ``w``
and the constraint rows ``g``.

``theta`` (:data:`THETA`) holds everything a scenario changes, so one compiled artifact serves every
scenario: the weights Q, R, Q_T [2.3], the slack penalty constants [2.11-2.13], d_safe, the body
rows' wall bound and the torque bounds per wheel. ``w`` and ``g`` are time-major blocks
(:class:`Layout`): ``w = [tau (2 per step), slacks (1 per step, per block that has one), states
(5 per step, multiple shooting)]``, ``g = [model defects (multiple shooting), corridor rows]``. A
layout gives each block its slice by name and the index array that shifts a solution one step
along the time axis (the last step repeated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Block", "Layout", "Slot", "ThetaLayout", "THETA", "THETA_NAMES", "N_THETA"]


@dataclass(frozen=True)
class Slot:
    """One named entry (``size`` 1) or group (per state or per wheel) of ``theta``."""

    name: str
    offset: int
    components: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        return max(len(self.components), 1)

    @property
    def slice(self) -> slice:
        return slice(self.offset, self.offset + self.size)

    def names(self) -> tuple[str, ...]:
        """The flat names of its entries (``Q_x``, ..., or the slot's own name)."""
        return tuple(f"{self.name}_{c}" for c in self.components) if self.components else (self.name,)


class ThetaLayout:
    """The slots of ``theta`` in order; ``index(name)`` of a single entry, ``slice(name)`` of a
    group; ValueError naming an unknown slot."""

    def __init__(self, spec: tuple[tuple[str, tuple[str, ...]], ...]) -> None:
        slots, offset = [], 0
        for name, components in spec:
            slot = Slot(name, offset, components)
            slots.append(slot)
            offset += slot.size
        self.slots = tuple(slots)
        self._by_name = {s.name: s for s in slots}
        self.names = tuple(n for s in slots for n in s.names())
        self.size = offset

    def __len__(self) -> int:
        return self.size

    def slot(self, name: str) -> Slot:
        try:
            return self._by_name[name]
        except KeyError:
            raise ValueError(f"theta has no slot {name!r}; slots: {list(self._by_name)}") from None

    def slice(self, name: str) -> slice:
        return self.slot(name).slice

    def index(self, name: str) -> int:
        slot = self.slot(name)
        if slot.components:
            raise ValueError(f"theta slot {name!r} has {slot.size} entries: use slice({name!r})")
        return slot.offset


_STATE = ("x", "y", "theta", "v", "omega")
_WHEELS = ("r", "l")
#: The runtime parameters of the NLP, after ``P`` in the step function's parameter vector.
THETA = ThetaLayout((
    ("Q", _STATE), ("R", _WHEELS), ("Q_T", _STATE),
    ("rho_base", ()), ("gamma", ()), ("lambda_lin", ()), ("d_safe", ()), ("wall_bound", ()),
    ("tau_min", _WHEELS), ("tau_max", _WHEELS)))
#: Flat names of ``theta``'s entries, in order (the exported C's ``NMPC_THETA_*``).
THETA_NAMES: tuple[str, ...] = THETA.names
N_THETA = len(THETA)


@dataclass(frozen=True)
class Block:
    """A time-major block of a vector: ``steps`` steps of ``dim`` entries from ``offset``."""

    name: str
    offset: int
    steps: int
    dim: int

    @property
    def size(self) -> int:
        return self.steps * self.dim

    @property
    def slice(self) -> slice:
        return slice(self.offset, self.offset + self.size)


class Layout:
    """Blocks of a vector in the order they were added (``add``): ``block(name)``, ``slice(name)``,
    ``size``, and ``shift_index()``."""

    def __init__(self) -> None:
        self.blocks: list[Block] = []
        self.size = 0

    def add(self, name: str, steps: int, dim: int) -> Block:
        """Append a block; ValueError for a name already there."""
        if name in self:
            raise ValueError(f"the layout already has a block {name!r}")
        block = Block(name, self.size, int(steps), int(dim))
        self.blocks.append(block)
        self.size += block.size
        return block

    def __contains__(self, name: object) -> bool:
        return any(b.name == name for b in self.blocks)

    def block(self, name: str) -> Block | None:
        """The block named ``name``, or None."""
        return next((b for b in self.blocks if b.name == name), None)

    def slice(self, name: str) -> slice:
        block = self.block(name)
        if block is None:
            raise ValueError(f"no block {name!r}; blocks: {[b.name for b in self.blocks]}")
        return block.slice

    def shift_index(self) -> np.ndarray:
        """Index array that shifts every block one step along the time axis, last step
        repeated: ``shifted = vector[index]``."""
        idx = np.arange(self.size)
        for b in self.blocks:
            for t in range(b.steps):
                src = b.offset + b.dim * min(t + 1, b.steps - 1)
                idx[b.offset + b.dim * t: b.offset + b.dim * (t + 1)] = np.arange(src, src + b.dim)
        return idx
