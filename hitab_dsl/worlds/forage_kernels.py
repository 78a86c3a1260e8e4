"""The foraging world's arithmetic, compiled: every agent of every run in one pass.

Used by :class:`hitab_dsl.worlds.forage.ForageRuns` for both engines, so the reference
interpreter (asking feature by feature) and the batched engine (asking for whole tables) get the
same numbers. Every formula repeats the numpy expression it replaced operation for operation
(``sqrt(dx*dx + dy*dy)``, ``(a + pi) % (2 pi) - pi``, ``arctan2``, ``hypot``), and the
nearest box is the one numpy's ``argmin`` over all boxes would pick (ties to the lower index):
boxes are bucketed in a grid whose cells are as wide as the farthest a box can be seen or
grabbed, and only the 3x3 cells around an agent can hold such a box.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Feature codes (ForageRuns.FEATURE_CODES) and what a target code means to this world.
F_DISTANCE, F_DIRECTION, F_SEE, F_ATTACHED, F_HOLDING, F_SIZE, F_DRAW = range(7)
T_DEPOSIT, T_NEAREST, T_UNKNOWN = 0, 1, 2
# Behavior codes.
B_FORWARD, B_LEFT, B_RIGHT, B_GRAB, B_RELEASE, B_DONE, B_UNKNOWN = range(7)

PI = math.pi
TWO_PI = 2 * math.pi
#: The authors' pulling rule (pulling = "nudge"): each holder moves its box this share of the
#: way to its own goal every step (agent/SimAgent.java L340, NUDGE_MULTIPLIER).
NUDGE = 0.1


@njit(cache=True)
def wrap(angle):
    shifted = angle + PI
    if 0.0 <= shifted < TWO_PI:  # already in range: ``%`` would return it unchanged (and
        return shifted - PI      # costs an fmod call, a tenth of a feature pass)
    return shifted % TWO_PI - PI


@njit(cache=True)
def _cell(value, size, cells):
    c = int(math.floor(value / size))
    if c < 0:
        return 0
    if c >= cells:
        return cells - 1
    return c


@njit(cache=True)
def geometry(position, box_position, box_radius, runs, agents, boxes, cell_size, cells, reach,
             sight, cell_start, cell_boxes, nearest, nearest_edge, seen_start, seen_box,
             hide_full, box_full, see_edge):
    """Per agent, the nearest box by edge distance (-1 and inf when none is within ``reach``,
    the farther of sight and grab) and that distance, floored at 0 (an agent inside a box).
    A box is a disc of ``box_radius`` at ``box_position``; the world passes its reference
    points there, with radius 0, when distances are to one point of a box (box_reference).
    With ``hide_full``, also the distance to the nearest box that is not ``box_full``
    (``see_edge``, inf when none is within reach): what ICanSeeABox reads then.

    Each grid cell lists the boxes whose edge can be within ``reach`` of a point of the cell
    (the box's disc grown by ``reach`` meets the cell's square), so an agent looks at its own
    cell's list only: every box that can be its answer is there, and the answer is the one
    numpy's argmin over all boxes picks. Also lists, per agent, the boxes whose edge is within
    ``sight`` (``seen_box[seen_start[a]:seen_start[a + 1]]``), for the controllers' features.
    Returns -1, or the list size needed when ``cell_boxes`` or ``seen_box`` is too small."""
    n_cells = cells * cells
    seen = 0
    seen_start[0] = 0
    for run in range(runs):
        b0 = run * boxes
        start = cell_start[run]
        start[:] = 0
        # Count, then fill (CSR: the boxes of cell k are cell_boxes[start[k]:start[k+1]]).
        for fill in range(2):
            for b in range(boxes):
                grown = box_radius[b] + reach
                x0 = _cell(box_position[b0 + b, 0] - grown, cell_size, cells)
                x1 = _cell(box_position[b0 + b, 0] + grown, cell_size, cells)
                y0 = _cell(box_position[b0 + b, 1] - grown, cell_size, cells)
                y1 = _cell(box_position[b0 + b, 1] + grown, cell_size, cells)
                for gy in range(y0, y1 + 1):
                    for gx in range(x0, x1 + 1):
                        k = gy * cells + gx
                        if fill == 0:
                            start[k + 1] += 1
                        else:
                            cell_boxes[run, start[k]] = b
                            start[k] += 1
            if fill == 0:
                for k in range(n_cells):
                    start[k + 1] += start[k]
                if start[n_cells] > cell_boxes.shape[1]:
                    return start[n_cells]  # the caller grows cell_boxes and asks again
        # The fill moved each start to the next cell's; shift back.
        for k in range(n_cells, 0, -1):
            start[k] = start[k - 1]
        start[0] = 0
        for i in range(agents):
            a = run * agents + i
            x, y = position[a, 0], position[a, 1]
            k = _cell(y, cell_size, cells) * cells + _cell(x, cell_size, cells)
            best = -1
            best_edge = np.inf
            see_best = np.inf
            for j in range(start[k], start[k + 1]):
                b = cell_boxes[run, j]
                dx = x - box_position[b0 + b, 0]
                dy = y - box_position[b0 + b, 1]
                squared = dx * dx + dy * dy
                # Surely farther than reach (the margin, relative, dwarfs the rounding of the
                # squares and of sqrt at any scale): it can be neither seen nor the answer, so
                # the square root is not needed.
                far = (reach + box_radius[b]) * (1.0 + 1e-12) + 1e-9
                if squared > far * far:
                    continue
                edge = np.sqrt(squared) - box_radius[b]
                if edge <= sight:
                    if seen >= seen_box.shape[0]:
                        return 2 * seen_box.shape[0] + 16
                    seen_box[seen] = b
                    seen += 1
                if edge < best_edge or (edge == best_edge and b < best):
                    best, best_edge = b, edge
                if hide_full and edge < see_best and not box_full[b0 + b]:
                    see_best = edge
            seen_start[a + 1] = seen
            if hide_full:
                see_edge[a] = max(see_best, 0.0) if see_best <= reach else np.inf
            if best >= 0 and best_edge <= reach:
                nearest[a] = best
                nearest_edge[a] = max(best_edge, 0.0)
            else:
                nearest[a] = -1
                nearest_edge[a] = np.inf
    return -1


@njit(cache=True)
def feature_pairs(slot_feature, slot_how, slot_value, rows, slot_ids, agents, named,
                  target_kind, params, position, heading, attached, box_position, box_size,
                  nearest, nearest_edge, see_edge, draw, deposit, sight, missing, boxes, table,
                  out):
    """Feature slot ``slot_ids[k]`` of agent row ``rows[k]``, for every pair ``k``: into
    ``out[rows[k], slot_ids[k]]`` when ``table``, else ``out[k, 0]``. A slot is feature code
    ``slot_feature[j]`` with its target (if any) the constant code ``slot_value[j]``
    (``slot_how[j] == 0``) or root parameter number ``slot_value[j]`` (``2``). ICanSeeABox
    reads ``see_edge`` (``nearest_edge`` itself unless full boxes are hidden from it), box
    directions ``box_position`` (the boxes' reference points). Returns -1, or the first target
    code this world does not know."""
    for k in range(rows.shape[0]):
        a = rows[k]
        j = slot_ids[k]
        # fused: begin feature (hitab_dsl/engine/generate_fused.py copies this block)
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
        # fused: end feature
        if table:
            out[a, j] = value
        else:
            out[k, 0] = value
    return -1


@njit(cache=True)
def act(rows, behavior, codes, agents, boxes, turn_rate, grab, forward, turn, attached,
        nearest, nearest_edge, released, position, box_position, offset):
    """Agent ``rows[i]`` performs behavior ``behavior[i]`` (the caller's code, -1 none; its
    world code is ``codes[behavior[i]]``) during the coming step. GrabBox attaches a free agent
    to its nearest box within grab range; boxes are shared; the box's offset from the agent at
    that moment is kept in ``offset`` (the nudge rule's goal). A release marks the box let go
    in ``released`` (run-major rows; read by the release collection rule). Returns -1, or the
    caller's code of a behavior this world does not implement."""
    for i in range(rows.shape[0]):
        b = behavior[i]
        if b < 0:
            continue
        a = rows[i]
        w = codes[b]
        if w == B_FORWARD:
            forward[a] = True
        elif w == B_LEFT:
            turn[a] = turn_rate
        elif w == B_RIGHT:
            turn[a] = -turn_rate
        elif w == B_GRAB:
            if boxes > 0 and attached[a] < 0 and nearest[a] >= 0 and nearest_edge[a] <= grab:
                attached[a] = nearest[a]
                held = (a // agents) * boxes + nearest[a]
                offset[a, 0] = box_position[held, 0] - position[a, 0]
                offset[a, 1] = box_position[held, 1] - position[a, 1]
        elif w == B_RELEASE:
            if attached[a] >= 0:
                released[(a // agents) * boxes + attached[a]] = True
            attached[a] = -1
        elif w != B_DONE:
            return b
    return -1


@njit(cache=True)
def move_agents(heading, turn, forward, attached, position, speed, arena, trig_heading, cos_h,
                sin_h, turn_at_wall, nudge, enough, agents, boxes):
    """Turn, then walk the free agents that go forward (clipped to the arena). An agent's
    cosine and sine are kept with the heading they are of (``trig_heading``) and computed
    again only when the heading is another number: most agents walk straight. With
    ``turn_at_wall`` a step that would leave the arena is taken facing the arena's centre
    instead (from where it would have ended), then clipped: the authors' Forward. With
    ``nudge`` the holders of a box that has ``enough`` holders walk too (their box follows
    them: box_velocities)."""
    for a in range(heading.shape[0]):
        heading[a] = wrap(heading[a] + turn[a])
        walks = attached[a] < 0
        if nudge and not walks:
            walks = enough[(a // agents) * boxes + attached[a]]
        if forward[a] and walks:
            h = heading[a]
            last = trig_heading[a]
            # NaN (never computed) equals nothing; 0.0 equals -0.0, but their sines differ
            if h != last or math.copysign(1.0, h) != math.copysign(1.0, last):
                cos_h[a] = math.cos(h)
                sin_h[a] = math.sin(h)
                trig_heading[a] = h
            x = position[a, 0] + speed * cos_h[a]
            y = position[a, 1] + speed * sin_h[a]
            if turn_at_wall and (x < 0.0 or y < 0.0 or x > arena or y > arena):
                h = wrap(math.atan2(0.5 * arena - y, 0.5 * arena - x))
                heading[a] = h
                cos_h[a] = math.cos(h)
                sin_h[a] = math.sin(h)
                trig_heading[a] = h
                x = position[a, 0] + speed * cos_h[a]
                y = position[a, 1] + speed * sin_h[a]
            position[a, 0] = min(max(x, 0.0), arena)
            position[a, 1] = min(max(y, 0.0), arena)


@njit(cache=True)
def box_velocities(runs, agents, boxes, attached, forward, position, box_size, box_position,
                   box_radius, arrived, deposit, speed, dt, arena, velocity, pulling,
                   contact_margin, dirty, write, active, nudge, offset):
    """Per box, the velocity its pullers give it this step: a box moves while at least
    ``size`` holders pull (go forward) and it has not just arrived, toward the deposit along
    the line from its lead (the holder nearest the deposit, ties to the lower index).

    And what the physics step must touch, box by box. pymunk moves a body by its velocity and
    by the overlap correction of its last contacts, and contacts leave velocity behind, so a
    box can move only if it moves by itself or touches a box or a wall; its body's velocity
    must be written if it moves, or if the body may hold a velocity from before (``dirty``: it
    moved or touched last step), which is then set to zero (``write``). A run with nothing to
    write is ``active`` False: its step would change nothing (every stepping run's positions
    are read back whole, so nothing here decides a read).

    With ``nudge`` (the authors' rule, agent/SimAgent.java L339-359) a box goes instead where
    its holders' goals draw it: each holder in turn (agent order) moves it ``NUDGE`` of the way
    to its goal, the holder's place plus the offset the box had from it when grabbed."""
    lead = np.empty(boxes, np.int64)
    lead_distance = np.empty(boxes)
    goal_x = np.empty(boxes)
    goal_y = np.empty(boxes)
    for run in range(runs):
        b0 = run * boxes
        for b in range(boxes):
            pulling[b0 + b] = 0
            lead[b] = -1
            lead_distance[b] = np.inf
            goal_x[b] = box_position[b0 + b, 0]
            goal_y[b] = box_position[b0 + b, 1]
        for i in range(agents):
            a = run * agents + i
            held = attached[a]
            if held < 0:
                continue
            if nudge:
                goal_x[held] += NUDGE * (position[a, 0] + offset[a, 0] - goal_x[held])
                goal_y[held] += NUDGE * (position[a, 1] + offset[a, 1] - goal_y[held])
            if forward[a]:
                pulling[b0 + held] += 1
            ox = deposit[0] - position[a, 0]
            oy = deposit[1] - position[a, 1]
            d = math.hypot(ox, oy)
            if d < lead_distance[held]:
                lead_distance[held] = d
                lead[held] = i
        any_box = False
        for b in range(boxes):
            velocity[b0 + b, 0] = 0.0
            velocity[b0 + b, 1] = 0.0
            moves = False
            if nudge:
                if not arrived[b0 + b]:
                    velocity[b0 + b, 0] = (goal_x[b] - box_position[b0 + b, 0]) / dt
                    velocity[b0 + b, 1] = (goal_y[b] - box_position[b0 + b, 1]) / dt
                    moves = velocity[b0 + b, 0] != 0.0 or velocity[b0 + b, 1] != 0.0
            elif pulling[b0 + b] >= box_size[b] and not arrived[b0 + b] and lead[b] >= 0:
                a = run * agents + lead[b]
                tx = deposit[0] - position[a, 0]
                ty = deposit[1] - position[a, 1]
                distance = math.hypot(tx, ty)
                if distance > 0:
                    scale = min(speed, distance) / max(distance, 1e-12)
                    velocity[b0 + b, 0] = tx * scale / dt
                    velocity[b0 + b, 1] = ty * scale / dt
                    moves = velocity[b0 + b, 0] != 0.0 or velocity[b0 + b, 1] != 0.0
            x, y, r = box_position[b0 + b, 0], box_position[b0 + b, 1], box_radius[b]
            touches = x - r < contact_margin or y - r < contact_margin or \
                x + r > arena - contact_margin or y + r > arena - contact_margin
            for c in range(boxes):
                if touches:
                    break
                if c != b:
                    dx = box_position[b0 + c, 0] - x
                    dy = box_position[b0 + c, 1] - y
                    squared = dx * dx + dy * dy
                    limit = r + box_radius[c] + contact_margin
                    # Surely apart (the margin, relative, dwarfs the rounding at any scale):
                    far = limit * (1.0 + 1e-12) + 1e-9
                    if squared > far * far:  # no square root needed
                        continue
                    touches = np.sqrt(squared) < limit
            write[b0 + b] = moves or touches or dirty[b0 + b]
            dirty[b0 + b] = moves or touches
            any_box = any_box or write[b0 + b]
        active[run] = any_box


@njit(cache=True)
def follow_boxes(runs, agents, boxes, attached, position, box_position, new_position, arena,
                 nudge):
    """Holders move with their box (clipped to the arena; not with ``nudge``, where they walk
    and the box follows); the boxes take their new places."""
    for run in range(runs if not nudge else 0):
        b0 = run * boxes
        for i in range(agents):
            a = run * agents + i
            held = attached[a]
            if held < 0:
                continue
            sx = new_position[b0 + held, 0] - box_position[b0 + held, 0]
            sy = new_position[b0 + held, 1] - box_position[b0 + held, 1]
            position[a, 0] = min(max(position[a, 0] + sx, 0.0), arena)
            position[a, 1] = min(max(position[a, 1] + sy, 0.0), arena)
    for k in range(box_position.shape[0]):
        box_position[k, 0] = new_position[k, 0]
        box_position[k, 1] = new_position[k, 1]


@njit(cache=True)
def mark_arrivals(runs, agents, boxes, attached, position, deposit, deposit_radius, arrived):
    """The boxes a holder has brought within the deposit radius have arrived: collected at the
    end of the next step."""
    for k in range(arrived.shape[0]):
        arrived[k] = False
    for run in range(runs):
        for i in range(agents):
            a = run * agents + i
            held = attached[a]
            if held < 0:
                continue
            dx = position[a, 0] - deposit[0]
            dy = position[a, 1] - deposit[1]
            if np.sqrt(dx * dx + dy * dy) <= deposit_radius:
                arrived[run * boxes + held] = True


@njit(cache=True)
def controller_values(feature, members, offsets, unit_run, boxes, attached, position, box_size,
                      box_position, box_radius, sight, out):
    """World-provided controller features; unit ``u`` heads agent rows
    ``members[offsets[u]:offsets[u + 1]]`` of run ``unit_run[u]``. ``feature`` 0: NeedsHelp,
    some agent holds a box needing more agents than the unit has; 1: ShareAtHeldBox, the
    largest share of the agents within ``sight`` of the edge of one box one of them holds (0
    when none holds one)."""
    held = np.zeros(max(boxes, 1), np.bool_)
    for u in range(offsets.shape[0] - 1):
        first, last = offsets[u], offsets[u + 1]
        size = last - first
        b0 = unit_run[u] * boxes
        held[:] = False
        any_held = False
        for k in range(first, last):
            if attached[members[k]] >= 0:
                held[attached[members[k]]] = True
                any_held = True
        if feature == 0:
            value = 0.0
            for b in range(boxes):
                if held[b] and box_size[b] > size:
                    value = 1.0
            out[u] = value
            continue
        if not any_held or size == 0:
            out[u] = 0.0
            continue
        best = 0
        for b in range(boxes):
            if not held[b]:
                continue
            cx, cy = box_position[b0 + b, 0], box_position[b0 + b, 1]
            count = 0
            for k in range(first, last):
                dx = position[members[k], 0] - cx
                dy = position[members[k], 1] - cy
                if np.sqrt(dx * dx + dy * dy) - box_radius[b] <= sight:
                    count += 1
            if count > best:
                best = count
        out[u] = best / size


@njit(cache=True)
def take_draws(chunk, used, agents, draw):
    """Every run's next ``agents`` numbers from its chunk of its generator's stream."""
    for run in range(chunk.shape[0]):
        at = used[run]
        for i in range(agents):
            draw[run * agents + i] = chunk[run, at + i]
        used[run] = at + agents


@njit(cache=True)
def unit_values(features, spans, units, firsts, columns, runs, agents, boxes, attached,
                box_size, seen_start, seen_box, counts, held, out):
    """World-provided controller features, for every request ``q`` at once: feature
    ``features[q]`` (0: NeedsHelp, some agent holds a box needing more agents than the unit
    has; 1: ShareAtHeldBox, the largest share of the agents within sight of the edge of one box
    one of them holds, 0 when none holds one) of the ``units[q]`` units of a level, unit ``i``
    of run ``r`` heading agents ``i * spans[q] ..`` of that run, into
    ``out[firsts[q] + r * units[q] + i, columns[q]]``. The same numbers as
    :func:`controller_values`, from the boxes each agent sees (geometry's lists) instead of every
    member against every held box."""
    # Only the boxes a unit's agents hold or see are touched, and put back after it: a unit
    # of five agents at level 1 would otherwise clear and scan every box of the world.
    held_list = np.empty(max(boxes, 1), np.int64)
    seen_list = np.empty(max(boxes, 1), np.int64)
    for b in range(boxes):
        held[b] = False
        counts[b] = 0
    for q in range(features.shape[0]):
        feature, span, count = features[q], spans[q], units[q]
        for run in range(runs):
            for u in range(count):
                first = run * agents + u * span
                n_held = 0
                for a in range(first, first + span):
                    h = attached[a]
                    if h >= 0 and not held[h]:
                        held[h] = True
                        held_list[n_held] = h
                        n_held += 1
                value = 0.0
                if feature == 0:  # NeedsHelp
                    for k in range(n_held):
                        if box_size[held_list[k]] > span:
                            value = 1.0
                elif n_held > 0:  # ShareAtHeldBox
                    n_seen = 0
                    for a in range(first, first + span):
                        for j in range(seen_start[a], seen_start[a + 1]):
                            b = seen_box[j]
                            if counts[b] == 0:
                                seen_list[n_seen] = b
                                n_seen += 1
                            counts[b] += 1
                    best = 0
                    for k in range(n_held):
                        if counts[held_list[k]] > best:
                            best = counts[held_list[k]]
                    value = best / span
                    for k in range(n_seen):
                        counts[seen_list[k]] = 0
                for k in range(n_held):
                    held[held_list[k]] = False
                out[firsts[q] + run * count + u, columns[q]] = value


@njit(cache=True)
def touch_lists(runs, boxes, stepping, active, write, velocity, write_single, order,
                space_velocity, plan, writes, write_velocity):
    """What the physics loop does for each run that steps, as one table (``plan``, a row per
    stepping run: run, how it writes, ``w0``, ``w1``; then a row of the totals), so the loop
    reads it with one ``tolist``. Writing: 0 nothing, 1 body by body (the bodies
    ``writes[w0:w1]``, numbered within the run, with ``write_velocity``), 2 in bulk (every
    body: ``space_velocity[run]`` filled, in pymunk's order ``order``). A run writes body by
    body up to ``write_single`` bodies; an idle run (stepping only so pymunk forgets old
    contacts) writes in bulk. Every run that steps is read back in bulk: pymunk can move a body
    no flag predicts (the correction of an overlap found in an earlier step), and a body left
    unread there put the world's copy of its position out of step with pymunk's (measured:
    exp3 runs that differed by a few boxes over 100,000 steps with the single reads on).
    Returns how many runs step."""
    n_step = n_write = 0
    for run in range(runs):
        if not stepping[run]:
            continue
        first = run * boxes
        to_write = 0
        for b in range(first, first + boxes):
            if write[b]:
                to_write += 1
        idle = not active[run]
        plan[n_step, 0] = run
        plan[n_step, 2] = plan[n_step, 3] = n_write
        if idle or to_write > write_single:
            plan[n_step, 1] = 2
            for b in range(boxes):
                space_velocity[run, order[b], 0] = velocity[first + b, 0]
                space_velocity[run, order[b], 1] = velocity[first + b, 1]
        elif to_write > 0:
            plan[n_step, 1] = 1
            for b in range(first, first + boxes):
                if write[b]:
                    writes[n_write] = b - first
                    write_velocity[n_write, 0] = velocity[b, 0]
                    write_velocity[n_write, 1] = velocity[b, 1]
                    n_write += 1
            plan[n_step, 3] = n_write
        else:
            plan[n_step, 1] = 0
        n_step += 1
    plan[n_step, :] = 0
    plan[n_step, 0] = n_write
    return n_step


@njit(cache=True)
def prepare_step(heading, turn, forward, attached, position, speed, arena, runs, agents, boxes,
                 box_size, box_position, box_radius, arrived, deposit, dt, velocity, pulling,
                 contact_margin, dirty, write, active, idle, idle_steps,
                 stepping, write_single, order, space_velocity, plan, writes,
                 write_velocity, trig_heading, cos_h, sin_h, turn_at_wall, nudge,
                 offset, enough):
    """The step's first half for every run: agents turn and walk (move_agents), boxes get
    their velocities and the bodies to touch (box_velocities); ``stepping[run]``: whether
    its pymunk step can change anything (something to write, or pymunk not yet clear of
    old contacts: ``idle`` counts the idle steps taken); and the lists the physics loop reads
    (touch_lists). Returns how many runs step."""
    if nudge and boxes > 0:  # which boxes have all their holders (the authors' Forward)
        for k in range(pulling.shape[0]):
            pulling[k] = 0
        for a in range(attached.shape[0]):
            if attached[a] >= 0:
                pulling[(a // agents) * boxes + attached[a]] += 1
        for k in range(pulling.shape[0]):
            enough[k] = pulling[k] >= box_size[k % boxes]
    move_agents(heading, turn, forward, attached, position, speed, arena, trig_heading, cos_h,
                sin_h, turn_at_wall, nudge, enough, agents, boxes)
    if boxes == 0:
        return 0
    box_velocities(runs, agents, boxes, attached, forward, position, box_size, box_position,
                   box_radius, arrived, deposit, speed, dt, arena, velocity, pulling,
                   contact_margin, dirty, write, active, nudge, offset)
    count = 0
    for run in range(runs):
        if active[run]:
            idle[run] = 0
            stepping[run] = True
        elif idle[run] >= idle_steps:
            stepping[run] = False  # nothing can move and pymunk holds no contact
        else:
            idle[run] += 1
            stepping[run] = True
        if stepping[run]:
            count += 1
    if count:
        touch_lists(runs, boxes, stepping, active, write, velocity, write_single, order,
                    space_velocity, plan, writes, write_velocity)
    return count


@njit(cache=True)
def finish_step(runs, agents, boxes, attached, position, box_position, new_position, arena,
                deposit, deposit_radius, arrived, forward, turn, chunk, chunk_used, draw,
                history, tick, collected, follow, arrive, nudge):
    """The step's second half: holders move with their boxes (``follow``), arrivals are
    marked (``arrive``; the caller collects last tick's arrivals between the two when there
    are any), the metric is recorded, the agents' behaviors are cleared and RandomDraw's next
    numbers taken. Returns how many runs need their chunk of numbers refilled for next tick."""
    if boxes > 0 and follow:
        follow_boxes(runs, agents, boxes, attached, position, box_position, new_position, arena,
                     nudge)
    if boxes > 0 and arrive:
        mark_arrivals(runs, agents, boxes, attached, position, deposit, deposit_radius, arrived)
    if not arrive:
        return -1
    for run in range(runs):
        history[run, tick] = collected[run]
    for a in range(forward.shape[0]):
        forward[a] = False
        turn[a] = 0.0
    take_draws(chunk, chunk_used, agents, draw)
    refill = 0
    for run in range(runs):
        if chunk_used[run] + agents > chunk.shape[1]:
            refill += 1
    return refill
