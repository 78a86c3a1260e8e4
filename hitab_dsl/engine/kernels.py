"""The batched engine's compiled kernels: one tick of every agent and every controller of every
run, over the arrays of a :class:`~hitab_dsl.engine.plan.Plan`.

Each kernel walks its rows in the order docs/semantics.md fixes for random draws (S9, H5):
controllers level by level from the top, units in index order, each stack top down; then the
agents in index order, each stack top down. Rows of several runs interleave by run, and each run
draws from its own stream (``draws[run]``), so a run's draws come in the same order as when it
runs alone. Floating-point work repeats the reference interpreter's operations exactly: the
float32 cast of a tree test, numpy's cumulative sum for a leaf, numpy's pairwise summation for
means.

Compiled with numba (``cache=True``: compiled once per machine, then loaded from
``__pycache__``). Setting ``NUMBA_DISABLE_JIT=1`` runs the same code as plain Python, which is
how the tests check that compilation changes nothing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hitab_dsl.engine.plan import (
    ARG_DERIVED,
    ARG_PARAM,
    ARGMAX,
    DERIVE_ARGMAX,
    DERIVE_CLOSEST,
    KIND_BASIC,
    KIND_CHILD,
    KIND_DIRECT,
    N_ANY,
    N_COLS,
    N_NANY,
    N_NCOLS,
    N_NSTATES,
    N_START,
    N_STATES,
    OP_AND,
    OP_CMP,
    OP_CONST,
    OP_MEMBER,
    OP_NOT,
    OP_OR,
    OP_RAISED,
    OP_TEST,
    REF_CFEAT,
    REF_FLAG,
    REF_LASTFLAG,
    REF_SLOT,
    S_ARGS,
    S_BEHAVIOR,
    S_BRAISES,
    S_CHILD,
    S_FLAG,
    S_KIND,
    S_NARGS,
    S_NRULES,
    S_ONCE,
    S_RAISES,
    S_RULES,
    S_TREE,
    SOURCE_WORLD,
)

#: The values of plan.py's constants these kernels were last compiled against. numba bakes
#: imported constants into the cached machine code and checks only this file's timestamp, so a
#: constant changed in plan.py alone would leave stale kernels: tests/test_engine.py compares
#: these with plan.py's, and updating them here is what makes numba compile again.
COMPILED_FOR = {
    "ARG_DERIVED": 3, "ARG_PARAM": 2, "ARGMAX": 1, "DERIVE_ARGMAX": 1, "DERIVE_CLOSEST": 0,
    "KIND_BASIC": 0, "KIND_CHILD": 1, "KIND_DIRECT": 2, "N_ANY": 5, "N_COLS": 3, "N_NANY": 6,
    "N_NCOLS": 4, "N_NSTATES": 1, "N_START": 2, "N_STATES": 0, "OP_AND": 6, "OP_CMP": 4,
    "OP_CONST": 0, "OP_MEMBER": 3, "OP_NOT": 5, "OP_OR": 7, "OP_RAISED": 1, "OP_TEST": 2,
    "REF_CFEAT": 3, "REF_FLAG": 1, "REF_LASTFLAG": 2, "REF_SLOT": 0, "S_ARGS": 10,
    "S_BEHAVIOR": 1, "S_BRAISES": 4, "S_CHILD": 2, "S_FLAG": 6, "S_KIND": 0, "S_NARGS": 11,
    "S_NRULES": 8, "S_ONCE": 3, "S_RAISES": 5, "S_RULES": 7, "S_TREE": 9, "SOURCE_WORLD": 1,
}

# ---- numbers as numpy computes them -----------------------------------------------------------


@njit(cache=True)
def _block_sum(a, lo, n):
    """numpy's pairwise summation of ``a[lo:lo+n]`` for n <= 128 (no further split)."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def pairwise_sum(a, n):
    """``np.sum(a[:n])`` exactly: numpy splits in halves (multiples of 8) down to blocks of at
    most 128 and sums those as :func:`_block_sum`; the halves are added back up the tree. Done
    here with an explicit stack of (start, length, partial sums)."""
    if n <= 128:
        return _block_sum(a, 0, n)
    # Post-order walk of numpy's split tree.
    starts = np.empty(64, np.int64)
    lengths = np.empty(64, np.int64)
    state = np.zeros(64, np.int64)  # 0: not split yet, 1: left done
    partial = np.zeros(64)
    top = 0
    starts[0], lengths[0] = 0, n
    result = 0.0
    while top >= 0:
        lo, length = starts[top], lengths[top]
        if length <= 128:
            value = _block_sum(a, lo, length)
            top -= 1
            while top >= 0:
                if state[top] == 1:  # the left half is in partial: this was the right half
                    value = partial[top] + value
                    top -= 1
                else:
                    break
            if top < 0:
                result = value
                break
            # The left half of ``top`` finished: keep it, go right.
            partial[top] = value
            state[top] = 1
            half = lengths[top] // 2
            half -= half % 8
            top += 1
            starts[top], lengths[top], state[top] = starts[top - 1] + half, \
                lengths[top - 1] - half, 0
            continue
        half = length // 2
        half -= half % 8
        top += 1
        starts[top], lengths[top], state[top] = lo, half, 0
    return result


# ---- conditions and trees ---------------------------------------------------------------------


@njit(cache=True, inline="always")
def holds(code_i, code_f, start, length, x, flags, stack):
    """Evaluate the postfix condition ``code[start:start+length]`` on feature vector ``x`` and
    flag mask ``flags`` (S2, S3)."""
    top = 0
    for q in range(start, start + length):
        op = code_i[q, 0]
        a = code_i[q, 1]
        if op == OP_CONST:
            stack[top] = a != 0
            top += 1
        elif op == OP_RAISED:
            stack[top] = ((flags >> a) & 1) != 0
            top += 1
        elif op == OP_TEST:
            stack[top] = x[a] != 0.0
            top += 1
        elif op == OP_MEMBER:
            value = int(x[a])
            stack[top] = 0 <= value < 63 and ((code_i[q, 2] >> value) & 1) != 0
            top += 1
        elif op == OP_CMP:
            v = x[a]
            w = code_f[q]
            c = code_i[q, 2]
            if c == 0:
                r = v < w
            elif c == 1:
                r = v <= w
            elif c == 2:
                r = v > w
            elif c == 3:
                r = v >= w
            elif c == 4:
                r = v == w
            else:
                r = v != w
            stack[top] = r
            top += 1
        elif op == OP_NOT:
            stack[top - 1] = not stack[top - 1]
        elif op == OP_AND:
            r = True
            for j in range(top - a, top):
                r = r and stack[j]
            top -= a
            stack[top] = r
            top += 1
        elif op == OP_OR:
            r = False
            for j in range(top - a, top):
                r = r or stack[j]
            top -= a
            stack[top] = r
            top += 1
    return stack[0]


# ---- agents -----------------------------------------------------------------------------------


@njit(cache=True)
def enter_agent(nodes, states, a, d, s, node_of, state_of, child_flags, pulsed, entered,
                raised_now):
    """S4: agent ``a`` enters state ``s`` at stack level ``d``; below it a fresh chain of
    sub-HFAs starts, each in its start state."""
    state_of[a, d] = s
    child_flags[a, d] = 0
    pulsed[a, d] = False
    entered[a, d] = True
    g = nodes[node_of[a, d], N_STATES] + s
    level = d
    while states[g, S_KIND] == KIND_CHILD:
        level += 1
        child = states[g, S_CHILD]
        start = nodes[child, N_START]
        node_of[a, level] = child
        state_of[a, level] = start
        child_flags[a, level] = 0
        pulsed[a, level] = False
        entered[a, level] = True
        raised_now[a, level] = 0
        g = nodes[child, N_STATES] + start
    for below in range(level + 1, node_of.shape[1]):
        node_of[a, below] = -1


@njit(cache=True)
def start_agent(tables, a, root, values, count, node_of, state_of, child_flags, pulsed,
                entered, raised_now, params):
    """A fresh instance of ``root`` on agent ``a``, its parameters ``values[:count]`` (H2)."""
    node_of[a, 0] = root
    for k in range(count):
        params[a, k] = values[k]
    raised_now[a, 0] = 0
    enter_agent(tables[0], tables[1], a, 0, tables[0][root, N_START], node_of, state_of,
                child_flags, pulsed, entered, raised_now)


@njit(cache=True)
def agent_demand(nodes, cols, node_of, active, d, stamp, tick, pair_rows, pair_slots):
    """The world features the active agents' level-``d`` automata read this tick and nobody has
    asked for yet, as (row, slot) pairs; marks them asked. Returns how many."""
    count = 0
    for a in range(node_of.shape[0]):
        if not active[a]:
            continue
        n = node_of[a, d]
        c0 = nodes[n, N_COLS]
        for j in range(nodes[n, N_NCOLS]):
            if cols[c0 + j, 0] == REF_SLOT:
                slot = cols[c0 + j, 1]
                if stamp[a, slot] != tick:
                    stamp[a, slot] = tick
                    pair_rows[count] = a
                    pair_slots[count] = slot
                    count += 1
    return count


@njit(cache=True)
def decide_agents(tables, d, node_of, state_of, child_flags, pulsed, entered, raised_now,
                  params, features, active, leaf, leaves, draws, draw_base, draw_depth,
                  agents_per_run, behavior, behavior_args, record, rec_node, rec_state,
                  rec_entered, rec_x, top_node, top_state, x, stack, stamp, tick, pair_rows,
                  pair_slots):
    """S2-S9 at stack level ``d`` for every agent still active (its stack reaches ``d``):
    evaluate the level's feature columns, decide, enter (S4), and, where the level runs a basic
    behavior, choose it (S7) and stop. Agents are independent within a tick (each reads the
    world as the tick found it), so levels go one at a time over all agents: the features the
    next level reads are known only now. Returns how many (row, slot) pairs the next level
    needs, written to ``pair_rows`` and ``pair_slots`` (see :func:`agent_demand`).

    S9 (block rule): agent ``a`` (run-local) at level ``d`` uses number ``draw_base + a *
    draw_depth + d`` of its run's row of ``draws``."""
    nodes, states, args, cols, rules, code_i, code_f, tree_nodes, thresholds, trees, \
        leaf_values, leaf_cumulative = tables
    count = 0
    for a in range(node_of.shape[0]):
        if not active[a]:
            continue
        # fused: begin level (generate_fused.py copies this block into fused.py)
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
            continue
        # fused: end level
        # A sub-HFA steps in its turn (S6): what it reads, next.
        child = node_of[a, d + 1]
        c0 = nodes[child, N_COLS]
        for j in range(nodes[child, N_NCOLS]):
            if cols[c0 + j, 0] == REF_SLOT:
                slot = cols[c0 + j, 1]
                if stamp[a, slot] != tick:
                    stamp[a, slot] = tick
                    pair_rows[count] = a
                    pair_slots[count] = slot
                    count += 1
    return count


@njit(cache=True)
def finish_agents(nodes, states, node_of, state_of, child_flags, pulsed, entered, raised_now,
                  leaf, flags_out):
    """S6, bottom up from each agent's leaf: what each level's behavior raised (read by
    ``raised()`` next tick); flag states raise for the parent and return to their start
    state. Writes the flags each agent raised anywhere in its stack."""
    for a in range(node_of.shape[0]):
        d = leaf[a]
        g = nodes[node_of[a, d], N_STATES] + state_of[a, d]
        raised = states[g, S_BRAISES]
        flags = 0
        for level in range(d, -1, -1):
            n = node_of[a, level]
            g = nodes[n, N_STATES] + state_of[a, level]
            if level < d:
                raised = raised_now[a, level + 1]
            child_flags[a, level] = raised
            raised_now[a, level] = states[g, S_RAISES]
            if states[g, S_FLAG] != 0:
                flags |= states[g, S_RAISES]
                enter_agent(nodes, states, a, level, nodes[n, N_START], node_of, state_of,
                            child_flags, pulsed, entered, raised_now)
        flags_out[a] = flags


# ---- controllers ------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _subordinate_x(refs, r0, nr, sub, is_agent, features, last_flags, cfeat, x):
    """The values an aggregate's or a derived target's argument reads on one subordinate."""
    for j in range(nr):
        kind = refs[r0 + j, 0]
        ref = refs[r0 + j, 1]
        if kind == REF_SLOT:
            x[j] = features[sub, ref]
        elif kind == REF_LASTFLAG:
            x[j] = 1.0 if ((last_flags[sub] >> ref) & 1) != 0 else 0.0
        else:  # REF_CFEAT
            x[j] = cfeat[sub, ref]


@njit(cache=True)
def controller_features(tables, levels, feature_rows, feature_offsets, refs, runs,
                        agents_per_run, features, last_flags, unit_raised, cfeat, history,
                        history_count, history_next, x, stack, values, window):
    """H1 for every unit of every run, bottom level first: aggregates over the immediate
    subordinates (agents: this tick's features and last tick's flags; controllers: their
    features, just computed, and last tick's flags), then each ``within N`` window takes the
    value. World-provided features are already in ``cfeat``."""
    code_i, code_f = tables[5], tables[6]
    depth = levels.shape[0]
    for li in range(depth - 1, -1, -1):
        units, group, first = levels[li, 0], levels[li, 1], levels[li, 3]
        agents_below = li == depth - 1
        for run in range(runs):
            for i in range(units):
                u = first + run * units + i
                if agents_below:
                    sub0 = run * agents_per_run + i * group
                else:
                    sub0 = levels[li + 1, 3] + run * levels[li + 1, 0] + i * group
                for f in range(levels[li, 4]):
                    row = feature_offsets[li] + f
                    if feature_rows[row, 0] == SOURCE_WORLD:
                        continue
                    aggregate = feature_rows[row, 1]
                    start, length = feature_rows[row, 2], feature_rows[row, 3]
                    r0, nr = feature_rows[row, 4], feature_rows[row, 5]
                    condition = feature_rows[row, 8] != 0
                    n = group
                    for j in range(group):
                        sub = sub0 + j
                        _subordinate_x(refs, r0, nr, sub, agents_below, features, last_flags,
                                       cfeat, x)
                        if condition:
                            sub_flags = last_flags[sub] if agents_below else unit_raised[sub]
                            values[j] = 1.0 if holds(code_i, code_f, start, length, x,
                                                     sub_flags, stack) else 0.0
                        else:  # mean/min/max of a feature: the value itself
                            values[j] = x[code_i[start, 1]]
                        # any / all are decided by the first true / false one: the rest
                        # cannot change them (conditions only read)
                        if (aggregate == 0 and values[j] != 0.0) or \
                                (aggregate == 1 and values[j] == 0.0):
                            n = j + 1
                            break
                    value = _aggregate(aggregate, values, n)
                    slot = feature_rows[row, 6]
                    if slot >= 0:  # within N
                        size = feature_rows[row, 7]
                        # fused: begin window (specialize.py copies it into a written pass)
                        history[u, slot, history_next[u, slot]] = value
                        history_next[u, slot] = (history_next[u, slot] + 1) % size
                        if history_count[u, slot] < size:
                            history_count[u, slot] += 1
                        count = history_count[u, slot]
                        oldest = (history_next[u, slot] - count) % size
                        for k in range(count):  # oldest first, as the deque holds them
                            window[k] = history[u, slot, (oldest + k) % size]
                        value = _aggregate_window(aggregate, window, count)
                        # fused: end window
                    cfeat[u, f] = value


@njit(cache=True)
def _aggregate(aggregate, values, n):
    if aggregate == 0:  # any
        for j in range(n):
            if values[j] != 0.0:
                return 1.0
        return 0.0
    if aggregate == 1:  # all
        for j in range(n):
            if values[j] == 0.0:
                return 0.0
        return 1.0
    if aggregate == 2:  # count
        return pairwise_sum(values, n)
    if aggregate == 3 or aggregate == 4:  # fraction, mean
        return pairwise_sum(values, n) / n if n else 0.0
    if n == 0:
        return 0.0
    best = values[0]
    for j in range(1, n):
        if aggregate == 5:
            if values[j] < best:
                best = values[j]
        elif values[j] > best:
            best = values[j]
    return best


@njit(cache=True)
def _aggregate_window(aggregate, window, n):
    if aggregate == 0:
        for j in range(n):
            if window[j] != 0.0:
                return 1.0
        return 0.0
    if aggregate == 1:
        for j in range(n):
            if window[j] == 0.0:
                return 0.0
        return 1.0
    return pairwise_sum(window, n) / n


@njit(cache=True)
def enter_controller(nodes, states, u, d, s, node_of, state_of, entered):
    """A controller unit enters state ``s`` at level ``d`` of its own stack (S4, H2)."""
    state_of[u, d] = s
    entered[u, d] = True
    g = nodes[node_of[u, d], N_STATES] + s
    level = d
    while states[g, S_KIND] == KIND_CHILD:
        level += 1
        child = states[g, S_CHILD]
        start = nodes[child, N_START]
        node_of[u, level] = child
        state_of[u, level] = start
        entered[u, level] = True
        g = nodes[child, N_STATES] + start
    for below in range(level + 1, node_of.shape[1]):
        node_of[u, below] = -1


@njit(cache=True)
def _derived(tables, derived, chain, refs, levels, li, run, i, j, agents_per_run, n_targets,
             features, last_flags, cfeat, unit_raised, positions, x, stack):
    """H3: the agent (run-local index) a derived target names for subordinate ``j`` of unit
    ``i`` at level ``li``."""
    code_i, code_f = tables[5], tables[6]
    derivation, c0 = derived[0], derived[1]
    depth = levels.shape[0]
    group = levels[li, 1]
    if derivation == DERIVE_CLOSEST:  # over agents only (checked by the plan)
        start, length, r0, nr = chain[c0, 0], chain[c0, 1], chain[c0, 2], chain[c0, 3]
        sub0 = run * agents_per_run + i * group
        me = sub0 + j
        best = -1
        best_distance = np.inf
        for k in range(group):
            other = sub0 + k
            if other == me:
                continue
            _subordinate_x(refs, r0, nr, other, True, features, last_flags, cfeat, x)
            if not holds(code_i, code_f, start, length, x, last_flags[other], stack):
                continue
            dx = positions[other, 0] - positions[me, 0]
            dy = positions[other, 1] - positions[me, 1]
            distance = np.sqrt(dx * dx + dy * dy)
            if distance < best_distance:  # the first of equals wins, as np.argmin
                best, best_distance = other, distance
        if best < 0:
            best = me  # nobody else qualifies: the subordinate itself (H3)
        return n_targets + best - run * agents_per_run
    # argmax / argmin, descending level by level to one agent.
    level = li
    unit_index = i
    step = 0
    while True:
        start, length = chain[c0 + step, 0], chain[c0 + step, 1]
        r0, nr = chain[c0 + step, 2], chain[c0 + step, 3]
        group = levels[level, 1]
        below_agents = level == depth - 1
        if below_agents:
            sub0 = run * agents_per_run + unit_index * group
        else:
            sub0 = levels[level + 1, 3] + run * levels[level + 1, 0] + unit_index * group
        pick = 0
        best_value = 0.0
        for k in range(group):
            _subordinate_x(refs, r0, nr, sub0 + k, below_agents, features, last_flags, cfeat,
                           x)
            value = x[code_i[start, 1]]
            if k == 0 or (value > best_value if derivation == DERIVE_ARGMAX
                          else value < best_value):
                pick, best_value = k, value
        if below_agents:
            return n_targets + sub0 + pick - run * agents_per_run
        unit_index = unit_index * group + pick
        level += 1
        step += 1


@njit(cache=True)
def step_controllers(tables, levels, derived_rows, chain, refs, directives, directive_args,
                     runs, agents_per_run, n_targets, features, last_flags, cfeat, positions,
                     c_node, c_state, c_entered, c_params, unit_raised, a_node, a_state,
                     a_child_flags, a_pulsed, a_entered, a_raised_now, a_params, leaves, draws,
                     draw_base, draw_depth, record, crec_depth, crec_node, crec_state, crec_x,
                     x, stack, scratch, values):
    """H2-H5: every unit decides top level first, units in index order, its stack top down;
    entering a direct state starts the directed behavior on every immediate subordinate (an
    agent or a controller below, which decides later this same tick). S9: unit ``i`` of a level
    whose units come after ``levels[li, 6]`` others in layout order uses number ``draw_base +
    (levels[li, 6] + i) * draw_depth + d`` of its run's draws at stack level ``d``."""
    nodes, states, args, cols, rules, code_i, code_f, tree_nodes, thresholds, trees, \
        leaf_values, leaf_cumulative = tables
    depth = levels.shape[0]
    for li in range(depth):
        units, group, first = levels[li, 0], levels[li, 1], levels[li, 3]
        for run in range(runs):
            for i in range(units):
                u = first + run * units + i
                d = 0
                raised = 0
                while True:
                    n = c_node[u, d]
                    c0 = nodes[n, N_COLS]
                    nc = nodes[n, N_NCOLS]
                    for j in range(nc):
                        x[j] = cfeat[u, cols[c0 + j, 1]]
                    if record and d == 0:
                        for j in range(nc):
                            crec_x[u, j] = x[j]
                    s = c_state[u, d]
                    # ---- S3, S9: the decision, as in step_agents. A controller's own
                    # instances never hold flags from below (H2): no flags.
                    g = nodes[n, N_STATES] + s
                    target = -1
                    rule0 = nodes[n, N_ANY]
                    for r in range(rule0, rule0 + nodes[n, N_NANY]):
                        if holds(code_i, code_f, rules[r, 0], rules[r, 1], x, 0, stack):
                            target = rules[r, 2]
                            break
                    if target < 0:
                        rule0 = states[g, S_RULES]
                        for r in range(rule0, rule0 + states[g, S_NRULES]):
                            if holds(code_i, code_f, rules[r, 0], rules[r, 1], x, 0, stack):
                                target = rules[r, 2]
                                break
                    if target < 0:
                        t = states[g, S_TREE]
                        if t < 0:
                            target = s
                        else:
                            at = trees[t, 0]
                            k = trees[t, 1]
                            while tree_nodes[at, 1] != -1:
                                if np.float32(x[tree_nodes[at, 0]]) <= thresholds[at]:
                                    at = tree_nodes[at, 1]
                                else:
                                    at = tree_nodes[at, 2]
                            leaf = tree_nodes[at, 3]
                            if leaves == ARGMAX:
                                target = 0
                                for q in range(1, k):
                                    if leaf_values[leaf + q] > leaf_values[leaf + target]:
                                        target = q
                            else:
                                # S9 (block rule): the unit's number for this level
                                u_draw = draws[run, draw_base + (levels[li, 6] + i) * draw_depth
                                               + d]
                                target = k
                                for q in range(k):
                                    if leaf_cumulative[leaf + q] > u_draw:
                                        target = q
                                        break
                                if target > k - 1:
                                    target = k - 1
                                while leaf_values[leaf + target] == 0.0 and target > 0:
                                    target -= 1
                    if target != s:
                        enter_controller(nodes, states, u, d, target, c_node, c_state,
                                         c_entered)
                        s = target
                    if record:
                        crec_node[u, d] = n
                        crec_state[u, d] = s
                    g = nodes[n, N_STATES] + s
                    if states[g, S_KIND] == KIND_DIRECT and c_entered[u, d]:
                        _direct(tables, levels, derived_rows, chain, refs, directives,
                                directive_args, states[g, S_CHILD], li, run, i, u,
                                agents_per_run, n_targets, features, last_flags, cfeat,
                                positions, c_node, c_state, c_entered, c_params, unit_raised,
                                a_node, a_state, a_child_flags, a_pulsed, a_entered,
                                a_raised_now, a_params, x, stack, scratch, values)
                    c_entered[u, d] = False
                    if states[g, S_FLAG] != 0:
                        raised |= states[g, S_RAISES]
                        enter_controller(nodes, states, u, d, nodes[n, N_START], c_node,
                                         c_state, c_entered)
                        break
                    if states[g, S_KIND] != KIND_CHILD:
                        break
                    d += 1
                if record:
                    crec_depth[u] = d + 1
                unit_raised[u] = raised


@njit(cache=True)
def _direct(tables, levels, derived_rows, chain, refs, directives, directive_args, directive,
            li, run, i, u, agents_per_run, n_targets, features, last_flags, cfeat, positions,
            c_node, c_state, c_entered, c_params, unit_raised, a_node, a_state, a_child_flags,
            a_pulsed, a_entered, a_raised_now, a_params, x, stack, scratch, values):
    """H2: every immediate subordinate of unit ``u`` starts the directed root."""
    depth = levels.shape[0]
    group = levels[li, 1]
    root = directives[directive, 0]
    a0, na = directives[directive, 1], directives[directive, 2]
    agents_below = li == depth - 1
    for j in range(group):
        for k in range(na):
            kind = directive_args[a0 + k, 0]
            value = directive_args[a0 + k, 1]
            if kind == ARG_PARAM:
                scratch[k] = c_params[u, int(value)]
            elif kind == ARG_DERIVED:
                scratch[k] = _derived(tables, derived_rows[int(value)], chain, refs, levels, li,
                                      run, i, j, agents_per_run, n_targets, features,
                                      last_flags, cfeat, unit_raised, positions, values,
                                      stack)
            else:
                scratch[k] = value
        if agents_below:
            a = run * agents_per_run + i * group + j
            start_agent(tables, a, root, scratch, na, a_node, a_state, a_child_flags, a_pulsed,
                        a_entered, a_raised_now, a_params)
        else:
            v = levels[li + 1, 3] + run * levels[li + 1, 0] + i * group + j
            c_node[v, 0] = root
            for k in range(na):
                c_params[v, k] = scratch[k]
            enter_controller(tables[0], tables[1], v, 0, tables[0][root, N_START], c_node,
                             c_state, c_entered)


# ---- one call per phase, over the engine's arrays as one object (arrays.py) ----------------


@njit(cache=True)
def mark_controller_slots(b, tick):
    """The agent features the controllers' aggregates read were just written this tick."""
    for a in range(b.stamp.shape[0]):
        for slot in b.controller_slots:
            b.stamp[a, slot] = tick


@njit(cache=True)
def decide_controllers(b, positions, draw_base):
    """Every controller's decisions and directives (H2-H5), its features computed."""
    step_controllers(b.tables, b.levels, b.c_derived, b.c_chains, b.c_refs, b.c_directives,
                     b.c_directive_args, b.runs, b.agents_per_run, b.n_targets, b.features,
                     b.last_flags, b.cfeat, positions, b.c_node, b.c_state, b.c_entered,
                     b.c_params, b.unit_raised, b.node, b.state, b.child_flags, b.pulsed,
                     b.entered, b.raised_now, b.params, b.leaves, b.draws, draw_base,
                     b.unit_draw_depth, b.record, b.crec_depth, b.crec_node, b.crec_state,
                     b.crec_x, b.x, b.stack, b.scratch, b.values)


@njit(cache=True)
def tick_controllers(b, positions, tick, draw_base):
    """Every controller of every run, one tick (H1-H5): the agent features their aggregates
    read were just written (marked asked for this tick), then aggregates and windows, then
    decisions and directives. A pass written out for the plan (specialize.py) has the
    aggregates as code and calls the other two parts."""
    mark_controller_slots(b, tick)
    controller_features(b.tables, b.levels, b.c_features, b.c_feature_offsets, b.c_refs, b.runs,
                        b.agents_per_run, b.features, b.last_flags, b.unit_raised, b.cfeat,
                        b.history, b.history_count, b.history_next, b.x, b.stack, b.values,
                        b.window)
    decide_controllers(b, positions, draw_base)


@njit(cache=True)
def begin_agents(b, tick):
    """Every agent active at the top of its stack; the (row, slot) pairs level 0 reads."""
    b.active[:] = True
    return agent_demand(b.tables[0], b.tables[3], b.node, b.active, 0, b.stamp, tick,
                        b.pair_rows, b.pair_slots)


@njit(cache=True)
def agents_at_level(b, d, tick, draw_base):
    """:func:`decide_agents` at stack level ``d``: how many (row, slot) pairs the next level
    needs, or -1 when no agent's stack goes deeper."""
    count = decide_agents(b.tables, d, b.node, b.state, b.child_flags, b.pulsed, b.entered,
                          b.raised_now, b.params, b.features, b.active, b.leaf, b.leaves,
                          b.draws, draw_base + b.unit_block, b.agent_draw_depth,
                          b.agents_per_run, b.behavior, b.behavior_args, b.record, b.rec_node,
                          b.rec_state, b.rec_entered, b.rec_x, b.top_node, b.top_state, b.x,
                          b.stack, b.stamp, tick, b.pair_rows, b.pair_slots)
    if count == 0:
        for a in range(b.active.shape[0]):
            if b.active[a]:
                return 0
        return -1
    return count


@njit(cache=True)
def end_agents(b):
    """:func:`finish_agents`, and the flags become what controllers read next tick."""
    finish_agents(b.tables[0], b.tables[1], b.node, b.state, b.child_flags, b.pulsed,
                  b.entered, b.raised_now, b.leaf, b.flags)
    b.last_flags[:] = b.flags


__all__ = ["agent_demand", "agents_at_level", "begin_agents", "controller_features",
           "decide_agents", "end_agents", "finish_agents", "holds", "pairwise_sum",
           "tick_controllers",
           "step_controllers", "KIND_DIRECT", "REF_CFEAT", "REF_FLAG", "REF_LASTFLAG",
           "ARG_DERIVED", "N_NSTATES", "S_CHILD"]
