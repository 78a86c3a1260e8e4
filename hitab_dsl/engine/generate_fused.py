"""Writes hitab_dsl/engine/fused.py: the agents' tick in one compiled call, for the foraging
world, made of the blocks kernels.py and forage_kernels.py mark ``# fused: begin ...``.

Why generated: the fused pass needs the agent-level decision of ``kernels.decide_agents`` and
the feature arithmetic of ``forage_kernels.feature_pairs`` inside one loop. Shared as numba
functions they cost more than they do: an inlined function's array arguments are reference
counted on every call (measured: feature_pairs went from 24 to 91 ns a pair, the decisions
tripled), and a plain call costs as much again. So the one copy of each block stays where it
is, and this script copies it into the fused loop; tests/test_engine.py checks that fused.py is
what this script writes now. After editing kernels.py, plan.py or forage_kernels.py:

    .venv/bin/python -m hitab_dsl.engine.generate_fused
"""

from __future__ import annotations

import sys
import textwrap

from hitab_dsl.atomic import atomic_write
from hitab_dsl.engine.fused_sources import FORAGE_KERNELS, HERE, KERNELS, sources_digest
from hitab_dsl.reading import own_source

TARGET = HERE / "fused.py"


def block(source: str, name: str, where: str) -> str:
    """The lines between ``# fused: begin <name>`` and ``# fused: end <name>``, dedented."""
    lines = source.splitlines(keepends=True)
    begin = [i for i, line in enumerate(lines)
             if line.strip().startswith(f"# fused: begin {name}")]
    end = [i for i, line in enumerate(lines) if line.strip() == f"# fused: end {name}"]
    if len(begin) != 1 or len(end) != 1 or end[0] <= begin[0]:
        raise SystemExit(f"{where}: expected one '# fused: begin {name}' line and one "
                         f"'# fused: end {name}' line after it; found {len(begin)} and "
                         f"{len(end)}")
    return textwrap.dedent("".join(lines[begin[0] + 1:end[0]]))


def level_block(source: str) -> str:
    """decide_agents' per-agent block; its one ``continue`` (a basic behavior ends the agent's
    walk) becomes ``break`` out of the fused loop's walk down the stack."""
    text = block(source, "level", "hitab_dsl/engine/kernels.py")
    ends = [line for line in text.splitlines() if line.strip() == "continue"]
    # One level in: under the basic-behavior test. A continue of an inner loop would become a
    # wrong break, so there must be no other.
    if ends != ["    continue"]:
        raise SystemExit("hitab_dsl/engine/kernels.py: the fused level block must end an "
                         "agent's walk with exactly one 'continue', one level in, and have no "
                         f"other; found {len(ends)}")
    return "".join("    break\n" if line == "    continue\n" else line
                   for line in text.splitlines(keepends=True))


def render() -> str:
    """fused.py as it should be now."""
    level = level_block(own_source(KERNELS).decode("utf-8"))
    feature = block(own_source(FORAGE_KERNELS).decode("utf-8"), "feature",
                    "hitab_dsl/worlds/forage_kernels.py")
    return TEMPLATE.format(
        digest=sources_digest(),
        feature=textwrap.indent(feature, " " * 24),
        level=textwrap.indent(level, " " * 12))


TEMPLATE = '''\
"""The agents' tick in one compiled call, for the foraging world (generated: do not edit).

Written by hitab_dsl/engine/generate_fused.py from the blocks of kernels.py (``decide_agents``)
and worlds/forage_kernels.py (``feature_pairs``) marked ``# fused:``; edit those, then run
``python -m hitab_dsl.engine.generate_fused``.

The general agent pass (kernels.py) goes level by level: every agent decides level 0, the world
computes what level 1 reads, every agent still active decides level 1, and so on, with a
(row, slot) list in between. Here each agent walks its whole stack in one loop and each feature
is computed where it is first read: one call a tick, no lists. The numbers are the same: the
features read the world as the tick found it (computing one changes nothing), each random
number is placed by index (S9's block rule), and the blocks are the same code.

Its blocks are copies, and numba's cache for it watches only this file, while its compiled code
holds kernels.py's, plan.py's and forage_kernels.py's too. So it is used only while those files
are the ones it was generated from (COMPILED_AGAINST, their digest). Otherwise the engine takes
the level-by-level pass, which runs those files as they are, and a warning says so.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

from hitab_dsl.engine.fused_sources import sources_digest
from hitab_dsl.engine.kernels import enter_agent, finish_agents, holds
from hitab_dsl.engine.plan import (
    ARG_PARAM,
    ARGMAX,
    KIND_BASIC,
    N_ANY,
    N_COLS,
    N_NANY,
    N_NCOLS,
    N_STATES,
    REF_SLOT,
    S_ARGS,
    S_BEHAVIOR,
    S_KIND,
    S_NARGS,
    S_NRULES,
    S_ONCE,
    S_RULES,
    S_TREE,
)
from hitab_dsl.worlds.forage_kernels import (
    F_ATTACHED,
    F_DIRECTION,
    F_DISTANCE,
    F_DRAW,
    F_HOLDING,
    F_SEE,
    F_SIZE,
    T_DEPOSIT,
    T_NEAREST,
    wrap,
)

COMPILED_AGAINST = "{digest}"
#: Whether kernels.py, plan.py and forage_kernels.py are still what this file was made from.
CURRENT = sources_digest() == COMPILED_AGAINST
if not CURRENT:
    warnings.warn("hitab_dsl/engine/fused.py is older than the kernels it copies: the batched "
                  "engine runs the level-by-level agent pass (correct, slower). Regenerate it: "
                  "python -m hitab_dsl.engine.generate_fused", RuntimeWarning, stacklevel=2)


@njit(cache=CURRENT)
def _forage_pass(tables, node_of, state_of, child_flags, pulsed, entered, raised_now, params,
                 features, stamp, active, leaf, leaves, draws, draw_base, draw_depth,
                 agents_per_run, behavior, behavior_args, record, rec_node, rec_state,
                 rec_entered, rec_x, top_node, top_state, x, stack, flags_out, last_flags, tick,
                 slot_feature, slot_how, slot_value, agents, named, target_kind, position,
                 heading, attached, box_position, box_size, nearest, nearest_edge, see_edge,
                 draw, deposit, sight, missing, boxes):
    nodes, states, args, cols, rules, code_i, code_f, tree_nodes, thresholds, trees, \\
        leaf_values, leaf_cumulative = tables
    for a in range(node_of.shape[0]):
        active[a] = True
        d = 0
        while d < node_of.shape[1] - 1:  # the plan's depth (node_of has one spare level)
            here = node_of[a, d]
            # specialize: begin columns (specialize.py writes this part per plan)
            first_column = nodes[here, N_COLS]
            for column in range(first_column, first_column + nodes[here, N_NCOLS]):
                if cols[column, 0] == REF_SLOT:  # a world feature: computed once a tick
                    j = cols[column, 1]
                    if stamp[a, j] != tick:
                        stamp[a, j] = tick
{feature}                        features[a, j] = value
{level}            d += 1
    finish_agents(nodes, states, node_of, state_of, child_flags, pulsed, entered, raised_now,
                  leaf, flags_out)
    last_flags[:] = flags_out
    return -1


@njit(cache=CURRENT)
def forage_agents(b, tick, draw_base, slot_feature, slot_how, slot_value, agents, named,
                  target_kind, position, heading, attached, box_position, box_size, nearest,
                  nearest_edge, see_edge, draw, deposit, sight, missing, boxes):
    """Every agent's tick (kernels.begin_agents, agents_at_level at every level, end_agents)
    with the foraging world's features (ForageRuns.feature_inputs) computed in the same loop.
    Returns -1, or the first target code the world does not know."""
    return _forage_pass(b.tables, b.node, b.state, b.child_flags, b.pulsed, b.entered,
                        b.raised_now, b.params, b.features, b.stamp, b.active, b.leaf, b.leaves,
                        b.draws, draw_base + b.unit_block, b.agent_draw_depth, b.agents_per_run,
                        b.behavior, b.behavior_args, b.record, b.rec_node, b.rec_state,
                        b.rec_entered, b.rec_x, b.top_node, b.top_state, b.x, b.stack, b.flags,
                        b.last_flags, tick, slot_feature, slot_how, slot_value, agents, named,
                        target_kind, position, heading, attached, box_position, box_size,
                        nearest, nearest_edge, see_edge, draw, deposit, sight, missing, boxes)


#: A world's ``FEATURE_KERNEL`` -> the agent pass that inlines its features (none while stale).
AGENT_PASSES = {{"forage": forage_agents}} if CURRENT else {{}}
'''


def main() -> int:
    text = render()
    if TARGET.exists() and own_source(TARGET).decode("utf-8") == text:
        print(f"{TARGET.relative_to(HERE.parents[1])} is up to date")
        return 0
    atomic_write(TARGET, text)
    print(f"wrote {TARGET.relative_to(HERE.parents[1])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
