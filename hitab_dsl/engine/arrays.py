"""The engine's arrays as one compiled object, so a kernel call passes one argument.

numba checks and unboxes every array argument of every call: a call shaped like
``decide_agents`` (43 arguments, twelve of them in the plan's table tuple) costs about 7 µs
before any work, and an exp3 tick made sixteen such calls. An :class:`EngineArrays` is a numba
structure (``numba.experimental.structref``) holding references to the same arrays: the kernels
read and write them in place, and the engine's own attributes stay the arrays the records and
tools look at. Its type is fixed (every field's dtype and dimensions), so the constructor and the
kernels that take it are compiled once per machine and cached like the rest.

With ``NUMBA_DISABLE_JIT=1`` it is a plain namespace with the same fields, and the
kernels run as Python over it.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from numba import config, njit, types
from numba.experimental import structref

I1, I2 = types.int64[::1], types.int64[:, ::1]
F1, F2, F3 = types.float64[::1], types.float64[:, ::1], types.float64[:, :, ::1]
B1, B2 = types.boolean[::1], types.boolean[:, ::1]

#: Plan.tables, the tuple the kernels unpack: nodes, states, args, cols, rules, code_i, code_f,
#: tree_nodes, thresholds, trees, leaf_values, leaf_cumulative.
TABLES = types.Tuple((I2, I2, F2, I2, I2, I2, F1, I2, F1, I2, F1, F1))

#: (field, type), in the constructor's order. The plan's tables, the controllers' tables, the
#: agents' and controllers' state, records, scratch and the sizes.
FIELDS = (
    ("tables", TABLES),
    ("levels", I2), ("c_features", I2), ("c_feature_offsets", I1), ("c_refs", I2),
    ("c_derived", I2), ("c_chains", I2), ("c_directives", I2), ("c_directive_args", F2),
    ("node", I2), ("state", I2), ("child_flags", I2), ("pulsed", B2), ("entered", B2),
    ("raised_now", I2), ("params", F2), ("last_flags", I1), ("features", F2), ("stamp", I2),
    ("pair_rows", I1), ("pair_slots", I1), ("active", B1), ("leaf", I1), ("top_node", I1),
    ("top_state", I1), ("behavior", I1), ("behavior_args", F2), ("flags", I1),
    ("controller_slots", I1),
    ("c_node", I2), ("c_state", I2), ("c_entered", B2), ("c_params", F2), ("unit_raised", I1),
    ("cfeat", F2), ("history", F3), ("history_count", I2), ("history_next", I2),
    ("draws", F2),
    ("rec_node", I2), ("rec_state", I2), ("rec_entered", B2), ("rec_x", F3),
    ("crec_depth", I1), ("crec_node", I2), ("crec_state", I2), ("crec_x", F2),
    ("x", F1), ("stack", B1), ("values", F1), ("window", F1), ("scratch", F1),
    ("runs", types.int64), ("agents_per_run", types.int64), ("n_targets", types.int64),
    ("leaves", types.int64), ("record", types.boolean), ("agent_draw_depth", types.int64),
    ("unit_draw_depth", types.int64), ("unit_block", types.int64),
)
NAMES = tuple(name for name, _ in FIELDS)


@structref.register
class EngineArraysType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(kind)) for name, kind in fields)


class EngineArrays(structref.StructRefProxy):
    """The engine's arrays, as the kernels take them (fields: :data:`FIELDS`)."""


structref.define_boxing(EngineArraysType, EngineArrays)
engine_arrays_type = EngineArraysType(FIELDS)

# numba sets a structure's fields one statement at a time: the constructor names them all
# (tests/test_engine.py checks it against FIELDS).
@njit(cache=True)
def _construct(tables, levels, c_features, c_feature_offsets, c_refs, c_derived, c_chains,
               c_directives, c_directive_args, node, state, child_flags, pulsed, entered,
               raised_now, params, last_flags, features, stamp, pair_rows, pair_slots, active,
               leaf, top_node, top_state, behavior, behavior_args, flags, controller_slots,
               c_node, c_state, c_entered, c_params, unit_raised, cfeat, history, history_count,
               history_next, draws, rec_node, rec_state, rec_entered, rec_x, crec_depth,
               crec_node, crec_state, crec_x, x, stack, values, window, scratch, runs,
               agents_per_run, n_targets, leaves, record, agent_draw_depth, unit_draw_depth,
               unit_block):
    b = structref.new(engine_arrays_type)
    b.tables = tables
    b.levels = levels
    b.c_features = c_features
    b.c_feature_offsets = c_feature_offsets
    b.c_refs = c_refs
    b.c_derived = c_derived
    b.c_chains = c_chains
    b.c_directives = c_directives
    b.c_directive_args = c_directive_args
    b.node = node
    b.state = state
    b.child_flags = child_flags
    b.pulsed = pulsed
    b.entered = entered
    b.raised_now = raised_now
    b.params = params
    b.last_flags = last_flags
    b.features = features
    b.stamp = stamp
    b.pair_rows = pair_rows
    b.pair_slots = pair_slots
    b.active = active
    b.leaf = leaf
    b.top_node = top_node
    b.top_state = top_state
    b.behavior = behavior
    b.behavior_args = behavior_args
    b.flags = flags
    b.controller_slots = controller_slots
    b.c_node = c_node
    b.c_state = c_state
    b.c_entered = c_entered
    b.c_params = c_params
    b.unit_raised = unit_raised
    b.cfeat = cfeat
    b.history = history
    b.history_count = history_count
    b.history_next = history_next
    b.draws = draws
    b.rec_node = rec_node
    b.rec_state = rec_state
    b.rec_entered = rec_entered
    b.rec_x = rec_x
    b.crec_depth = crec_depth
    b.crec_node = crec_node
    b.crec_state = crec_state
    b.crec_x = crec_x
    b.x = x
    b.stack = stack
    b.values = values
    b.window = window
    b.scratch = scratch
    b.runs = runs
    b.agents_per_run = agents_per_run
    b.n_targets = n_targets
    b.leaves = leaves
    b.record = record
    b.agent_draw_depth = agent_draw_depth
    b.unit_draw_depth = unit_draw_depth
    b.unit_block = unit_block
    return b


def make_arrays(**values) -> EngineArrays | SimpleNamespace:
    """The kernels' view of ``values`` (every name of :data:`FIELDS`; arrays are kept, not
    copied)."""
    missing = [name for name in NAMES if name not in values]
    if missing or len(values) != len(NAMES):
        extra = sorted(set(values) - set(NAMES))
        raise TypeError(f"engine array fields missing {missing}, unknown {extra}")
    if config.DISABLE_JIT:
        return SimpleNamespace(**values)
    for name, kind in FIELDS:
        if isinstance(kind, types.Array):
            _check(name, kind, values[name])
        elif isinstance(kind, types.BaseTuple):
            if len(values[name]) != len(kind.types):
                raise TypeError(f"engine array field {name}: expected {len(kind.types)} "
                                f"arrays, got {len(values[name])}")
            for k, (inner, value) in enumerate(zip(kind.types, values[name])):
                _check(f"{name}[{k}]", inner, value)
    return _construct(*(values[name] for name in NAMES))


def _check(name: str, kind: types.Array, value) -> None:
    if not (isinstance(value, np.ndarray) and value.ndim == kind.ndim
            and value.dtype == np.dtype(str(kind.dtype)) and value.flags.c_contiguous):
        raise TypeError(f"engine array field {name}: expected a C-contiguous {kind}, got "
                        f"{getattr(value, 'dtype', type(value))} {getattr(value, 'shape', '')}")


__all__ = ["EngineArrays", "FIELDS", "NAMES", "make_arrays"]
