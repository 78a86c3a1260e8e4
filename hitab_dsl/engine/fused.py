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

COMPILED_AGAINST = "19a630ec3b8fb0ad"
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
    nodes, states, args, cols, rules, code_i, code_f, tree_nodes, thresholds, trees, \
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
                        feature = slot_feature[j]
                        value = 0.0
                        if feature == F_ATTACHED:
                            value = 1.0 if attached[a] >= 0 else 0.0
                        elif feature == F_SIZE:
                            held = attached[a]
                            value = float(box_size[held]) if held >= 0 and boxes > 0 else 0.0
                        elif feature == F_DRAW:
                            value = draw[a]
                        elif feature == F_SEE:
                            value = 1.0 if see_edge[a] <= sight else 0.0
                        else:
                            code = int(slot_value[j]) if slot_how[j] == 0 else int(params[a, int(slot_value[j])])
                            measure = True  # the distance to a point (the deposit, an agent), not a box edge
                            is_known = True
                            distance = 0.0
                            px = py = 0.0
                            run = a // agents  # not for the features above: a division per pair costs
                            if code >= named:  # another agent of the run
                                other = run * agents + (code - named)
                                px, py = position[other, 0], position[other, 1]
                                if feature == F_HOLDING:
                                    theirs = attached[other]
                                    value = 1.0 if theirs >= 0 and attached[a] == theirs else 0.0
                            elif feature == F_HOLDING:  # only agents hold boxes
                                value = 0.0
                            elif target_kind[code] == T_DEPOSIT:
                                px, py = deposit[0], deposit[1]
                            elif target_kind[code] == T_NEAREST:
                                measure = False
                                if boxes == 0:
                                    is_known, distance = False, missing
                                else:
                                    b = max(nearest[a], 0)
                                    px = box_position[run * boxes + b, 0]
                                    py = box_position[run * boxes + b, 1]
                                    is_known, distance = nearest_edge[a] <= sight, nearest_edge[a]
                            else:
                                return code
                            if feature == F_DISTANCE:
                                if measure:
                                    dx = px - position[a, 0]
                                    dy = py - position[a, 1]
                                    distance = np.sqrt(dx * dx + dy * dy)
                                value = distance if is_known else missing
                            elif feature == F_DIRECTION:  # bearing from the heading, positive to the left
                                if is_known:
                                    value = wrap(math.atan2(py - position[a, 1], px - position[a, 0])
                                                 - heading[a])
                                else:
                                    value = 0.0
                        features[a, j] = value
            n = node_of[a, d]
            c0 = nodes[n, N_COLS]
            nc = nodes[n, N_NCOLS]
            for j in range(nc):  # S2: the node's feature columns, in order
                ref = cols[c0 + j, 1]
                if cols[c0 + j, 0] == REF_SLOT:
                    x[j] = features[a, ref]
                else:  # REF_FLAG: raised by the current state's behavior last tick
                    x[j] = 1.0 if ((child_flags[a, d] >> ref) & 1) != 0 else 0.0
            # specialize: end columns (specialize.py replaces fused.py's copy up to here)
            if record:
                for j in range(nc):
                    rec_x[a, d, j] = x[j]
            s = state_of[a, d]
            flags = child_flags[a, d]
            # ---- S3, S9: the decision. The same block is in step_controllers: written out in
            # both (not a helper) because a call with this many arrays costs more than the
            # decision itself (numba's reference counts).
            g = nodes[n, N_STATES] + s
            # specialize: begin rules (specialize.py writes fused.py's copy as comparisons)
            target = -1
            rule0 = nodes[n, N_ANY]
            for r in range(rule0, rule0 + nodes[n, N_NANY]):
                if holds(code_i, code_f, rules[r, 0], rules[r, 1], x, flags, stack):
                    target = rules[r, 2]
                    break
            if target < 0:
                rule0 = states[g, S_RULES]
                for r in range(rule0, rule0 + states[g, S_NRULES]):
                    if holds(code_i, code_f, rules[r, 0], rules[r, 1], x, flags, stack):
                        target = rules[r, 2]
                        break
            # specialize: end rules
            if target < 0:
                t = states[g, S_TREE]
                if t < 0:
                    target = s  # nothing applies: stay
                else:
                    # specialize: begin tree (specialize.py writes fused.py's copy as tests)
                    at = trees[t, 0]
                    k = trees[t, 1]
                    while tree_nodes[at, 1] != -1:  # float32 tests, as scikit-learn
                        if np.float32(x[tree_nodes[at, 0]]) <= thresholds[at]:
                            at = tree_nodes[at, 1]
                        else:
                            at = tree_nodes[at, 2]
                    lf = tree_nodes[at, 3]
                    # specialize: end tree
                    if leaves == ARGMAX:  # ties to the state declared first, as np.argmax
                        target = 0
                        for q in range(1, k):
                            if leaf_values[lf + q] > leaf_values[lf + target]:
                                target = q
                    else:
                        run = a // agents_per_run  # here only: a division per agent costs
                        u = draws[run, draw_base + (a - run * agents_per_run) * draw_depth + d]
                        target = k
                        for q in range(k):  # np.searchsorted(cumulative, u, side="right")
                            if leaf_cumulative[lf + q] > u:
                                target = q
                                break
                        if target > k - 1:
                            target = k - 1
                        while leaf_values[lf + target] == 0.0 and target > 0:
                            target -= 1  # u fell past the last mass (rounding)
            if target != s:  # S4; naming the current state means stay (S5)
                enter_agent(nodes, states, a, d, target, node_of, state_of, child_flags, pulsed,
                            entered, raised_now)
                s = target
            if record:
                rec_node[a, d] = n
                rec_state[a, d] = s
                rec_entered[a, d] = entered[a, d]
            if d == 0:  # what pictures label an agent with (its record's top level)
                top_node[a] = n
                top_state[a] = s
            entered[a, d] = False
            g = nodes[n, N_STATES] + s
            if states[g, S_KIND] == KIND_BASIC:
                if states[g, S_ONCE] != 0 and pulsed[a, d]:  # S7: already ran
                    behavior[a] = -1
                else:
                    behavior[a] = states[g, S_BEHAVIOR]
                    first = states[g, S_ARGS]
                    for j in range(states[g, S_NARGS]):
                        if args[first + j, 0] == ARG_PARAM:
                            behavior_args[a, j] = params[a, int(args[first + j, 1])]
                        else:
                            behavior_args[a, j] = args[first + j, 1]
                pulsed[a, d] = True
                leaf[a] = d
                active[a] = False
                break
            d += 1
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
AGENT_PASSES = {"forage": forage_agents} if CURRENT else {}
