"""Worlds as the batched engine sees them: several runs at once, agents as rows, names as codes.

The reference interpreter asks a world (:mod:`hitab_dsl.runtime.protocol`) one feature for one
group of agents at a time, by name. The batched engine asks for every feature column of every
agent of every run at once, with targets and behaviors given as integer codes (its plan's
vocabulary, :mod:`hitab_dsl.engine.plan`). A :class:`WorldBatch` answers those questions.

:class:`ProtocolRuns` makes a batch from any protocol worlds, one per run, by asking each the
reference interpreter's questions (grouping agents by argument values, acting in the same
first-appearance order). It is how the batched engine runs the tiny, scripted and patrol worlds;
the foraging world implements the batch natively (:class:`hitab_dsl.worlds.forage.ForageRuns`),
with the same arithmetic whichever engine asks.
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

from hitab_dsl.runtime.protocol import ArgumentValue, World

# How a slot argument is given (the plan's codes; repeated here so worlds need no engine).
ARG_TARGET = 0
ARG_NUMBER = 1
ARG_PARAM = 2


class Vocabulary(Protocol):
    """What a batch needs to know of the engine's plan: its names, in code order."""

    targets: tuple[str, ...]
    behaviors: tuple[str, ...]
    behavior_kinds: tuple[tuple[str, ...], ...]


class WorldBatch(Protocol):
    """``runs`` runs of ``agents_per_run`` agents; agent ``a`` of run ``r`` is row ``r * N + a``."""

    runs: int
    agents_per_run: int

    def bind(self, vocabulary: Vocabulary) -> None:
        """Learn the engine's codes for targets and behaviors, once, before the first tick."""
        ...

    def feature_pairs(self, slots: Sequence, rows: np.ndarray, slot_ids: np.ndarray,
                      params: np.ndarray, out: np.ndarray) -> None:
        """For each pair ``i``, write feature ``slots[slot_ids[i]]`` of agent row ``rows[i]``
        into ``out[rows[i], slot_ids[i]]``; a slot argument given as root parameter ``k``
        reads ``params[row, k]``. The engine asks only for what the agents read this tick."""
        ...

    def controller_values(self, name: str, span: int, units: int) -> np.ndarray:
        """World-provided controller feature ``name`` of each unit: unit ``i`` of run ``r``
        heads agents ``i * span .. (i + 1) * span - 1`` of that run. Shape (runs * units,)."""
        ...

    def positions_all(self) -> np.ndarray:
        """(runs * N, 2): where every agent is (controllers' ``closest``)."""
        ...

    def act_all(self, behavior: np.ndarray, arguments: np.ndarray) -> None:
        """Every agent performs behavior code ``behavior[row]`` (-1: none) with ``arguments``."""
        ...

    def advance(self) -> None:
        ...

    # Optional: a world whose compiled feature arithmetic the engine holds a copy of
    # (hitab_dsl.engine.fused) says which (``FEATURE_KERNEL``, a key of fused.AGENT_PASSES) and
    # offers ``feature_inputs(slots)``, the arrays that copy reads, ``feature_codes(slots)``,
    # each slot's feature code (the first of those arrays, without bringing anything up to
    # date: a specialized pass writes them in as constants, hitab_dsl.engine.specialize), and
    # ``unknown_target(code)``, the error for a target it lacks. The engine then calls neither
    # feature_pairs for the agents nor any per-level method.


def decode(code: float, kind: str, targets: Sequence[str]) -> ArgumentValue:
    """An argument value as the protocol passes it: a target's name (``agent:<i>`` beyond the
    named targets), a bool, or a float."""
    if kind == "target":
        index = int(code)
        return targets[index] if index < len(targets) else f"agent:{index - len(targets)}"
    if kind == "bool":
        return bool(code)
    return float(code)


class ProtocolRuns:
    """A :class:`WorldBatch` over one protocol world per run."""

    def __init__(self, worlds: Sequence[World]):
        if not worlds:
            raise ValueError("The 'worlds' parameter of ProtocolRuns must not be empty.")
        counts = {w.agent_count for w in worlds}
        if len(counts) != 1:
            raise ValueError(f"every run must have as many agents; got {sorted(counts)}")
        self.worlds = list(worlds)
        self.runs = len(self.worlds)
        self.agents_per_run = counts.pop()
        self._local = np.arange(self.agents_per_run, dtype=np.int64)
        self._vocabulary: Vocabulary | None = None

    def bind(self, vocabulary: Vocabulary) -> None:
        self._vocabulary = vocabulary

    @property
    def vocabulary(self) -> Vocabulary:
        assert self._vocabulary is not None, "bind() first"
        return self._vocabulary

    def feature_pairs(self, slots, rows, slot_ids, params, out) -> None:
        targets = self.vocabulary.targets
        n = self.agents_per_run
        # By slot, then run, then argument values: one protocol call per group, agents in
        # index order (the reference asks agent by agent; a world gives the same either way).
        order = np.lexsort((rows, slot_ids))
        rows, slot_ids = rows[order], slot_ids[order]
        start = 0
        while start < len(rows):
            column = int(slot_ids[start])
            stop = start
            while stop < len(rows) and slot_ids[stop] == column:
                stop += 1
            slot = slots[column]
            groups: dict[tuple, list[int]] = {}
            for row in rows[start:stop]:
                row = int(row)
                values = tuple(params[row, int(v)] if how == ARG_PARAM else v
                               for how, v in slot.arguments)
                groups.setdefault((row // n, values), []).append(row)
            for (run, values), members in groups.items():
                arguments = tuple(decode(v, kind, targets) for v, kind in zip(values, slot.kinds))
                index = np.array(members, dtype=np.int64)
                out[index, column] = self.worlds[run].feature(slot.feature, arguments,
                                                              index - run * n)
            start = stop

    def controller_values(self, name: str, span: int, units: int) -> np.ndarray:
        out = np.zeros(self.runs * units)
        for run, world in enumerate(self.worlds):
            ask = getattr(world, "controller_feature", None)
            if ask is None:
                from hitab_dsl.runtime.interpreter import RuntimeFault

                raise RuntimeFault(f"controller feature `{name}` is provided by the world, and "
                                   "this world has no controller_feature()")
            for unit in range(units):
                members = np.arange(unit * span, (unit + 1) * span, dtype=np.int64)
                out[run * units + unit] = float(ask(name, (), members))
        return out

    def positions_all(self) -> np.ndarray:
        parts = []
        for world in self.worlds:
            positions = getattr(world, "positions", None)
            if positions is None:
                from hitab_dsl.runtime.interpreter import RuntimeFault

                raise RuntimeFault("`closest(...)` targets need world.positions(agents)")
            parts.append(positions(self._local))
        return np.concatenate(parts).reshape(-1, 2)

    def act_all(self, behavior, arguments) -> None:
        vocabulary = self.vocabulary
        n = self.agents_per_run
        for run, world in enumerate(self.worlds):
            # Grouped by behavior and arguments, in the order each group first appears (S1).
            groups: dict[tuple, list[int]] = {}
            for agent in range(n):
                code = int(behavior[run * n + agent])
                if code < 0:
                    continue
                kinds = vocabulary.behavior_kinds[code]
                values = tuple(decode(arguments[run * n + agent, k], kind, vocabulary.targets)
                               for k, kind in enumerate(kinds))
                groups.setdefault((vocabulary.behaviors[code], values), []).append(agent)
            for (name, values), agents in groups.items():
                world.act(name, values, np.array(agents, dtype=np.int64))

    def advance(self) -> None:
        for world in self.worlds:
            world.advance()
