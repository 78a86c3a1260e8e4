"""The paper's foraging world (section 5) on pymunk: agents pull circular boxes to a deposit.

Agents are plain numpy arrays (position, heading, the box each holds or -1): they are points,
they do not collide with anything, and they are clipped to the walled arena. pymunk holds the
boxes, as dynamic circles that cannot rotate, and the four walls, as static segments; box
state is read and written in bulk with :mod:`pymunk.batch` (one read of all positions, one
write of all velocities per step). A box moves only while at least ``size`` attached agents
pull it (perform ``Forward``); it then heads for the deposit at the agents' speed, along the
line from its lead puller (the holder nearest the deposit) to the deposit, and its agents move
with it. The tick a holder comes within the deposit radius the box has arrived: its holders
keep it for one more tick (the one at home sees itself there with the box and releases it, as
the paper's ReturnWithBox does), then it is collected and a new box of the same size appears at
a random free place. Every choice the paper leaves open is in docs/worlds.md; the config's
``[mechanics]`` switches several of them to what the authors' code does (docs/fidelity.md).

Two classes, one world:

- :class:`ForageRuns` holds any number of independent runs of one config in shared arrays (run
  ``r``'s agents are rows ``r * N .. r * N + N - 1``), each with its own pymunk space and its
  own seeded generator. It is the batched engine's world (:class:`~hitab_dsl.worlds.batch.
  WorldBatch`): features for every agent of every run in one compiled pass
  (:mod:`hitab_dsl.worlds.forage_kernels`).
- :class:`ForageWorld` is one run, speaking the runtime's protocol
  (:mod:`hitab_dsl.runtime.protocol`) as the reference interpreter uses it: features by name
  over an index array of agents, targets by name, unknown names raise
  :class:`UnknownPrimitive`. ``ForageWorld(config, seed=s)`` is a batch of one run;
  ``runs.world(r)`` is run ``r`` of a batch, its arrays views into the batch's.

Both compute with the same kernels, so a run gives the same numbers whichever engine runs it
and however many runs share its batch. A run's physics step is skipped while nothing in it can
move (no box pulled, none touching another or a wall, and enough idle steps taken for pymunk
to have forgotten past contacts): pymunk's step is then exactly the identity, so skipping it
changes nothing but the time taken.
"""

from __future__ import annotations

import hashlib
import logging
import math
from typing import Sequence

import numpy as np
import pymunk
import pymunk.batch as batch

from hitab_dsl.runtime.protocol import Arguments, UnknownPrimitive
from hitab_dsl.worlds import forage_kernels as k
from hitab_dsl.worlds.config import ForageConfig
from hitab_dsl.worlds.registry import FORAGE

log = logging.getLogger(__name__)

#: What DistanceTo reads when its target does not exist (no box in sight): the declared
#: maximum of the feature in library/forage/world.hfa (more than the 225x225 diagonal).
MISSING_DISTANCE = 320.0
#: Boxes are placed at least this far apart (edge to edge), and at least ``deposit_radius +
#: grab + PLACEMENT_GAP`` from the deposit, so that nobody can grab a box while in the deposit.
PLACEMENT_GAP = 1.0
#: Attempts to place one box before giving up (the config check keeps boxes well under this).
PLACEMENT_ATTEMPTS = 10_000
#: Boxes closer than this (edge to edge, or to a wall) count as touching: their run's physics
#: step is not skipped. Any margin is exact (an unneeded step is the identity); this one is
#: far above rounding.
CONTACT_MARGIN = 1e-6
#: A physics step writes a body's velocity by itself when it is the only one to write (a bulk
#: write of every body costs about two single ones), more in bulk. Either way the numbers are
#: the same: a body not written already holds the velocity it would be given (zero). Positions
#: are always read back in bulk (forage_kernels.touch_lists says why).
WRITE_BODY_BY_BODY = 1
#: RandomDraw reads each run's generator this many ticks ahead.
DRAW_CHUNK = 64

FEATURE_CODES = {"DistanceTo": k.F_DISTANCE, "DirectionTo": k.F_DIRECTION,
                 "ICanSeeABox": k.F_SEE, "IAmAttachedToABox": k.F_ATTACHED,
                 "HoldingTheBoxOf": k.F_HOLDING, "AttachedBoxSize": k.F_SIZE,
                 "RandomDraw": k.F_DRAW}
BEHAVIOR_CODES = {"Forward": k.B_FORWARD, "RotateLeft": k.B_LEFT, "RotateRight": k.B_RIGHT,
                  "GrabBox": k.B_GRAB, "ReleaseBox": k.B_RELEASE,
                  "ReleaseBoxAndFinish": k.B_RELEASE, "Done": k.B_DONE}
TARGET_KINDS = {"Deposit": k.T_DEPOSIT, "NearestVisibleBox": k.T_NEAREST}
CONTROLLER_CODES = {"NeedsHelp": 0, "ShareAtHeldBox": 1}
PROTOCOL_TARGETS = tuple(TARGET_KINDS)  # the protocol path's target codes: these, then agents


class PlacementError(RuntimeError):
    """No free place for a box was found (the arena is too crowded)."""


class ForageRuns:
    """``len(seeds)`` independent runs of the foraging world ``config`` (see the module doc)."""

    name = "forage"
    FEATURES = tuple(FORAGE.features)
    BEHAVIORS = tuple(FORAGE.behaviors)
    TARGETS = FORAGE.targets
    CONTROLLER_FEATURES = tuple(FORAGE.controller_features)
    #: The compiled features an engine may inline: the block of forage_kernels.feature_pairs
    #: marked ``# fused: feature``, copied into hitab_dsl.engine.fused.
    FEATURE_KERNEL = "forage"

    def __init__(self, config: ForageConfig | None = None,
                 seeds: Sequence[int | np.random.SeedSequence] | None = None):
        self.config = c = config or ForageConfig()
        seeds = [c.seed] if seeds is None else list(seeds)
        if not seeds:
            raise ValueError("The 'seeds' parameter of ForageRuns must name at least one run.")
        self.runs = R = len(seeds)
        self.agents_per_run = N = c.agents
        self.seed_sequences = [s if isinstance(s, np.random.SeedSequence)
                               else np.random.SeedSequence(s) for s in seeds]
        self.rngs = [np.random.default_rng(s) for s in self.seed_sequences]
        self.deposit = np.array(c.deposit_point, dtype=float)
        # Boxes, in the canonical order: config entries in order, each entry's boxes in turn.
        self.box_size = np.array([kind.size for kind in c.boxes for _ in range(kind.count)],
                                 dtype=np.int64)
        self.box_radius = np.array([c.box_radius(int(s)) for s in self.box_size], dtype=float)
        B = self.boxes = len(self.box_size)
        self.box_position = np.zeros((R * B, 2))
        self.position = np.zeros((R * N, 2))
        self.heading = np.zeros(R * N)
        self.attached = np.full(R * N, -1, dtype=np.int64)  # box index (in its run), or -1
        self.draw = np.zeros(R * N)
        self.resamples = np.zeros(R, dtype=np.int64)
        # RandomDraw's numbers: each run's generator read DRAW_CHUNK ticks ahead; placing a box
        # (which draws from the same generator) first puts it back where one tick at a time
        # would have left it (_sync_rng), so the stream is the same either way.
        self._chunk = np.zeros((R, DRAW_CHUNK * N))
        self._chunk_used = np.full(R, DRAW_CHUNK * N, dtype=np.int64)  # all used: refill
        self._chunk_state: list[dict | None] = [None] * R
        for run in range(R):
            rng = self.rngs[run]
            for box in range(B):
                self.box_position[run * B + box] = self._free_place(run, box,
                                                                    placed=np.arange(box))
            # Agents: uniformly at random over the arena, random headings.
            self.position[run * N:(run + 1) * N] = rng.uniform(0.0, c.arena, size=(N, 2))
            if c.mechanics.start == "deposit":  # drawn all the same: the stream is unchanged
                self.position[run * N:(run + 1) * N] = self.deposit
            self.heading[run * N:(run + 1) * N] = rng.uniform(-math.pi, math.pi, size=N)
            self.draw[run * N:(run + 1) * N] = rng.random(N)
        self.collected = np.zeros(R, dtype=np.int64)
        self.arrived = np.zeros(R * B, dtype=bool)  # arrived last tick: collected this one
        self.tick = 0
        self._history = np.zeros((R, 1024), dtype=np.int64)
        self.forward = np.zeros(R * N, dtype=bool)
        self.turn = np.zeros(R * N)
        # cos and sin of each agent's heading, and the heading they are of (move_agents)
        self._trig_heading = np.full(R * N, np.nan)
        self._cos_heading = np.zeros(R * N)
        self._sin_heading = np.zeros(R * N)
        # Nearest box of every agent (-1: none within sight or grab), computed once a tick.
        self.nearest = np.full(R * N, -1, dtype=np.int64)
        self.nearest_edge = np.full(R * N, np.inf)
        self._geometry_tick = -1
        # The grid of geometry(): cells about as wide as the reach, at most 256 x 256.
        reach = max(c.sight, c.grab)
        self._reach = reach
        self._cells = max(1, min(int(math.ceil(c.arena / max(reach, 1e-9))), 256))
        self._cell_size = c.arena / self._cells
        self._cell_start = np.zeros((R, self._cells * self._cells + 1), dtype=np.int64)
        self._cell_boxes = np.zeros((R, max(16 * B, 1)), dtype=np.int64)
        self._seen_start = np.zeros(R * N + 1, dtype=np.int64)  # boxes each agent sees
        self._seen_box = np.zeros(max(R * N, 16), dtype=np.int64)
        # The mechanics options (config.Mechanics, docs/fidelity.md). Distances to one point
        # of each box (box_reference "corner"): geometry sees discs of radius 0 there.
        m = c.mechanics
        self._corner = m.box_reference == "corner"
        self._corner_offset = np.tile(self.box_radius, R)[:, None]
        self._reference_position = np.zeros((R * B, 2)) if self._corner else self.box_position
        self._reference_radius = np.zeros(B) if self._corner else self.box_radius
        # ICanSeeABox blind to boxes with all their holders (full_boxes_visible false).
        self._hide_full = not m.full_boxes_visible
        self._box_full = np.zeros(R * B, dtype=bool)
        self.see_edge = np.full(R * N, np.inf) if self._hide_full else self.nearest_edge
        # Boxes let go of since the last step (the "release" collection rule reads them).
        self._released = np.zeros(R * B, dtype=bool)
        self._release_rule = m.collection == "release"
        # The authors' pulling (pulling "nudge"): each holder's offset from its box at the grab,
        # and which boxes have all their holders this step.
        self._nudge = m.pulling == "nudge"
        self._offset = np.zeros((R * N, 2))
        self._enough = np.zeros(R * B, dtype=bool)
        self._unit_counts = np.zeros(max(B, 1), dtype=np.int64)
        self._unit_held = np.zeros(max(B, 1), dtype=bool)
        self._velocity = np.zeros((R * B, 2))
        self._pulling = np.zeros(R * B, dtype=np.int64)
        self._active = np.zeros(R, dtype=bool)
        self._stepping = np.zeros(R, dtype=bool)
        self._dirty = np.ones(R * B, dtype=bool)  # a body's velocity may not be zero
        self._write = np.zeros(R * B, dtype=bool)
        # What the physics loop does, a row per stepping run (forage_kernels.touch_lists).
        self._step_plan = np.zeros((R + 1, 4), dtype=np.int64)
        self._writes = np.zeros(max(R * B, 1), dtype=np.int64)
        self._write_velocity = np.zeros((max(R * B, 1), 2))
        self._idle = np.zeros(R, dtype=np.int64)  # physics steps taken since anything moved
        self._values: list[dict[tuple, np.ndarray]] = [{} for _ in range(R)]  # protocol cache
        self._values_tick = -1
        self._rows = np.arange(R * N, dtype=np.int64)
        self._spec: tuple | None = None  # the engine's slots as feature codes
        self._controller_codes: dict[tuple, tuple[np.ndarray, ...]] = {}
        self._target_kind = np.zeros(0, dtype=np.int64)
        self._named = 0
        self._behavior_codes = np.zeros(0, dtype=np.int64)
        self.spaces: list[pymunk.Space] = []
        self.bodies: list[list[pymunk.Body]] = []
        self._space_buffers: list[tuple[batch.Buffer, batch.Buffer]] = []  # write, read
        walks = [self._build_space(run) for run in range(R)]
        # Every space is built the same way, so pymunk walks their bodies in the same order:
        # one velocity array for every run's rows (each run's Buffer bound to its row once;
        # set_float_buf reads the array's current contents each time) and one scatter for
        # every bulk read.
        count, self._space_order = walks[0] if R else (1, np.zeros(B, dtype=np.int64))
        for run, (other_count, other_order) in enumerate(walks):
            if other_count != count or not np.array_equal(other_order, self._space_order):
                raise RuntimeError(f"pymunk walks run {run}'s bodies in another order than "
                                   "run 0's, though both spaces were built alike")
        self._space_velocity = np.zeros((R, count, 2))
        for (write, _), velocity_rows in zip(self._space_buffers, self._space_velocity):
            write.set_float_buf(velocity_rows)
        # pymunk forgets a contact after this many steps without it (collision_persistence).
        self._idle_steps = int(self.spaces[0].collision_persistence) + 1 if R else 4
        self._refill()  # RandomDraw's numbers for the first ticks

    def world(self, run: int) -> "ForageWorld":
        """Run ``run`` as a protocol world; its arrays are views into this batch's."""
        if not 0 <= run < self.runs:
            raise IndexError(f"the batch has {self.runs} runs; no run {run}")
        world = ForageWorld.__new__(ForageWorld)
        world._bind(self, run)
        return world

    # ---- pymunk ------------------------------------------------------------------------------

    def _build_space(self, run: int) -> tuple[int, np.ndarray]:
        """Run ``run``'s pymunk space, and how pymunk walks it: its body count and each box's
        row in that walk."""
        c = self.config
        space = pymunk.Space()
        space.threads = 1
        space.gravity = (0.0, 0.0)
        a = c.arena
        for start, end in (((0, 0), (a, 0)), ((a, 0), (a, a)), ((a, a), (0, a)), ((0, a), (0, 0))):
            wall = pymunk.Segment(space.static_body, start, end, 0.0)
            wall.elasticity, wall.friction = 0.0, 0.0
            space.add(wall)
        bodies: list[pymunk.Body] = []
        B = self.boxes
        for box in range(B):  # canonical order
            body = pymunk.Body(float(self.box_size[box]), math.inf)  # boxes do not rotate
            body.position = tuple(self.box_position[run * B + box])
            shape = pymunk.Circle(body, float(self.box_radius[box]))
            shape.elasticity, shape.friction = 0.0, 0.0
            space.add(body, shape)
            bodies.append(body)
        self.spaces.append(space)
        self.bodies.append(bodies)
        # pymunk.batch walks the space's own body order (it includes the static body): find
        # each box's row once.
        buffer = batch.Buffer()
        batch.get_space_bodies(space, batch.BodyFields.BODY_ID, buffer)
        ids = np.frombuffer(buffer.int_buf(), dtype=np.uintp).copy()
        row_of = {int(i): r for r, i in enumerate(ids)}
        rows = np.array([row_of[body.id] for body in bodies], dtype=np.int64)
        self._space_buffers.append((batch.Buffer(), batch.Buffer()))
        return len(ids), rows

    def _physics(self, stepping: int, new_position: np.ndarray) -> None:
        """One pymunk step of each of the ``stepping`` runs that step: the velocities
        box_velocities says to write (body by body when one, in bulk when more or on the idle
        steps that let pymunk forget old contacts), the step, and every body's position read
        back in bulk (pymunk.batch), as pymunk has it.

        What to do comes from prepare_step as one table for all runs (touch_lists), read here
        as Python numbers with one ``tolist``: this loop is the world's only per-run Python,
        and each numpy call in it cost several microseconds a tick (an exp3 tick spent a tenth
        of itself here when it made ten)."""
        B = self.boxes
        *plan, (n_writes, *_) = self._step_plan[:stepping + 1].tolist()
        writes = self._writes[:n_writes].tolist()
        write_velocity = self._write_velocity[:n_writes].tolist()
        bulk_runs: list[int] = []  # runs read: their boxes' rows, in pymunk's order
        bulk_reads: list = []
        dt = self.config.dt
        velocity_field, position_field = batch.BodyFields.VELOCITY, batch.BodyFields.POSITION
        for run, how_write, w0, w1 in plan:
            write, read = self._space_buffers[run]
            space = self.spaces[run]
            if how_write == 2:  # touch_lists filled the run's row of _space_velocity
                batch.set_space_bodies(space, velocity_field, write)
            elif how_write:
                bodies = self.bodies[run]
                for j in range(w0, w1):
                    bodies[writes[j]].velocity = write_velocity[j]
            space.step(dt)
            read.clear()
            batch.get_space_bodies(space, position_field, read)
            bulk_runs.append(run)
            bulk_reads.append(read.float_buf())  # valid until this Buffer's next use
        if bulk_runs:  # every read at once: one copy, one scatter
            rows = np.frombuffer(b"".join(bulk_reads), dtype=np.float64)
            rows = rows.reshape(len(bulk_runs), self._space_velocity.shape[1], 2)
            new_position.reshape(self.runs, B, 2)[bulk_runs] = rows[:, self._space_order]

    def set_box(self, run: int, box: int, position) -> None:
        """Put ``box`` of run ``run`` at ``position``, at rest (its body too)."""
        B = self.boxes
        self.box_position[run * B + box] = position
        body = self.bodies[run][box]
        body.position = tuple(float(v) for v in self.box_position[run * B + box])
        body.velocity = (0.0, 0.0)
        self.spaces[run].reindex_shapes_for_body(body)
        self._idle[run] = 0  # let pymunk settle whatever the move touched
        self.invalidate()

    # ---- placement ---------------------------------------------------------------------------

    def _free_place(self, run: int, box: int, placed: np.ndarray) -> np.ndarray:
        """A random centre for ``box`` of run ``run`` clear of the deposit and of the ``placed``
        boxes (indices in the run); with ``placement = "anywhere"`` the first draw, wherever it
        falls (pymunk then pushes overlapping boxes apart)."""
        c = self.config
        self._sync_rng(run)
        rng = self.rngs[run]
        r = self.box_radius[box]
        if c.mechanics.placement == "anywhere":
            return rng.uniform(r, c.arena - r, size=2)
        keep_out = c.deposit_radius + c.grab + PLACEMENT_GAP
        others = self.box_position[run * self.boxes + placed]
        for attempt in range(PLACEMENT_ATTEMPTS):
            point = rng.uniform(r, c.arena - r, size=2)
            clear_of_deposit = np.linalg.norm(point - self.deposit) - r > keep_out
            gaps = np.linalg.norm(others - point, axis=1) - self.box_radius[placed] - r
            if clear_of_deposit and np.all(gaps > PLACEMENT_GAP):
                if attempt:
                    self.resamples[run] += attempt
                    log.debug("run %d box %d (size %d): placed after %d resample(s)", run, box,
                              self.box_size[box], attempt)
                return point
        raise PlacementError(f"no free place for box {box} (size {self.box_size[box]}) after "
                             f"{PLACEMENT_ATTEMPTS} attempts; the arena is too crowded")

    # ---- geometry, once per tick ---------------------------------------------------------------

    def invalidate(self) -> None:
        """Something moved outside a step (a test, a demonstrator): recompute what depends on it."""
        self._geometry_tick = -1
        self._values_tick = -1

    def geometry(self) -> None:
        """Every agent's nearest box (by edge distance) within sight or grab, once per tick."""
        if self._geometry_tick == self.tick:
            return
        if self.boxes:
            position, radius = self.reference_points()
            if self._hide_full:
                self._mark_full()
            while True:
                need = k.geometry(self.position, position, radius,
                                  self.runs, self.agents_per_run, self.boxes, self._cell_size,
                                  self._cells, self._reach, self.config.sight,
                                  self._cell_start, self._cell_boxes, self.nearest,
                                  self.nearest_edge, self._seen_start, self._seen_box,
                                  self._hide_full, self._box_full, self.see_edge)
                if need < 0:
                    break
                if need > self._seen_box.shape[0]:
                    self._seen_box = np.zeros(need, dtype=np.int64)
                else:
                    self._cell_boxes = np.zeros((self.runs, 2 * need), dtype=np.int64)
        else:
            self.nearest[:] = -1
            self.nearest_edge[:] = np.inf
            self.see_edge[:] = np.inf
            self._seen_start[:] = 0
        self._geometry_tick = self.tick

    def reference_points(self) -> tuple[np.ndarray, np.ndarray]:
        """What distances to a box are measured to, as discs (position rows, radius per box):
        the boxes themselves (to the edge), or with ``box_reference = "corner"`` the corner
        (x - r, y - r) of each box's bounding square with radius 0 (the authors' ``Box.loc``)."""
        if not self._corner:
            return self.box_position, self.box_radius
        np.subtract(self.box_position, self._corner_offset, out=self._reference_position)
        return self._reference_position, self._reference_radius

    def _mark_full(self) -> None:
        """Which boxes have as many holders as they need (the authors' isEnoughAttachments)."""
        N, B = self.agents_per_run, self.boxes
        rows = np.flatnonzero(self.attached >= 0)
        holders = np.bincount(rows // N * B + self.attached[rows], minlength=self.runs * B)
        np.greater_equal(holders, np.tile(self.box_size, self.runs), out=self._box_full)

    def compute(self, slot_feature: np.ndarray, slot_how: np.ndarray, slot_value: np.ndarray,
                rows: np.ndarray, slot_ids: np.ndarray, named: int, target_kind: np.ndarray,
                params: np.ndarray, out: np.ndarray, table: bool) -> int:
        """Features of (row, slot) pairs into ``out``; see forage_kernels.feature_pairs."""
        self.geometry()
        c = self.config
        return k.feature_pairs(slot_feature, slot_how, slot_value, rows, slot_ids,
                               self.agents_per_run, named, target_kind, params, self.position,
                               self.heading, self.attached, self.reference_points()[0],
                               self.box_size, self.nearest, self.nearest_edge, self.see_edge,
                               self.draw, self.deposit, c.sight, MISSING_DISTANCE, self.boxes,
                               table, out)

    # ---- the batch interface (hitab_dsl.worlds.batch.WorldBatch) ------------------------------

    def bind(self, vocabulary) -> None:
        self._named = len(vocabulary.targets)
        self._target_names = tuple(vocabulary.targets)
        self._target_kind = np.array([TARGET_KINDS.get(t, k.T_UNKNOWN)
                                      for t in vocabulary.targets], dtype=np.int64)
        self._behavior_names = tuple(vocabulary.behaviors)
        self._behavior_codes = np.array([BEHAVIOR_CODES.get(b, k.B_UNKNOWN)
                                         for b in vocabulary.behaviors], dtype=np.int64)

    def feature_pairs(self, slots, rows, slot_ids, params, out) -> None:
        unknown = self.compute(*self._slot_spec(slots), rows, slot_ids, self._named,
                               self._target_kind, params, out, True)
        if unknown >= 0:
            raise self.unknown_target(unknown)

    def feature_inputs(self, slots) -> tuple:
        """What forage_kernels.feature_pairs reads besides the pairs, the engine's parameters and
        its output, in its order: for an engine that computes the features in its own compiled
        loop (hitab_dsl.engine.fused.forage_agents). Brings the nearest boxes up to date
        first."""
        self.geometry()
        c = self.config
        return (*self._slot_spec(slots), self.agents_per_run, self._named, self._target_kind,
                self.position, self.heading, self.attached, self.reference_points()[0],
                self.box_size, self.nearest, self.nearest_edge, self.see_edge, self.draw,
                self.deposit, c.sight, MISSING_DISTANCE, self.boxes)

    def feature_codes(self, slots) -> np.ndarray:
        """Each slot's feature code, as feature_inputs gives it (a library naming a feature
        this world lacks: UnknownPrimitive)."""
        return self._slot_spec(slots)[0]

    def unknown_target(self, code: int) -> UnknownPrimitive:
        """The error for target code ``code``, which a feature named and this world lacks."""
        return UnknownPrimitive("target", self._target_names[code], self.TARGETS)

    def _slot_spec(self, slots) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The engine's slots as this world's codes, once: feature, how its target is given
        (0 a constant code, 2 a root parameter), the code or parameter number."""
        if self._spec is None or self._spec[0] is not slots:
            rows = []
            for slot in slots:
                code = FEATURE_CODES.get(slot.feature)
                if code is None:
                    raise UnknownPrimitive("feature", slot.feature, self.FEATURES)
                how, value = slot.arguments[0] if slot.arguments else (0, 0.0)
                rows.append((code, how, value))
            self._spec = (slots, (np.array([r[0] for r in rows], dtype=np.int64),
                                  np.array([r[1] for r in rows], dtype=np.int64),
                                  np.array([r[2] for r in rows], dtype=np.float64)))
        return self._spec[1]

    def controller_values(self, name: str, span: int, units: int) -> np.ndarray:
        out = np.zeros((self.runs * units, 1))
        self.controller_table([name], [span], [units], [0], [0], out)
        return out[:, 0]

    def controller_table(self, names, spans, units, firsts, columns, out) -> None:
        """Several levels' world-provided controller features at once: feature ``names[q]``
        of the ``units[q]`` units per run heading ``spans[q]`` agents each, into
        ``out[firsts[q] + run * units[q] + unit, columns[q]]`` (the batch interface's
        ``controller_values``, in one pass)."""
        # The same request every tick: its arrays once (tuple() of a tuple is the tuple itself).
        key = tuple(map(tuple, (names, spans, units, firsts, columns)))
        request = self._controller_codes.get(key)
        if request is None:
            for name in names:
                if name not in CONTROLLER_CODES:
                    raise UnknownPrimitive("controller feature", name, self.CONTROLLER_FEATURES)
            request = self._controller_codes[key] = (
                np.array([CONTROLLER_CODES[n] for n in names], dtype=np.int64),
                *(np.asarray(v, dtype=np.int64) for v in key[1:]))
        self.geometry()
        k.unit_values(*request, self.runs, self.agents_per_run, self.boxes, self.attached,
                      self.box_size, self._seen_start, self._seen_box, self._unit_counts,
                      self._unit_held, out)

    def positions_all(self) -> np.ndarray:
        return self.position

    def act_all(self, behavior: np.ndarray, arguments: np.ndarray) -> None:
        self.geometry()
        codes = self._behavior_codes
        unknown = k.act(self._rows, behavior, codes, self.agents_per_run, self.boxes,
                        self.config.turn_rate, self.config.grab, self.forward, self.turn,
                        self.attached, self.nearest, self.nearest_edge, self._released,
                        self.position, self.box_position, self._offset)
        if unknown >= 0:
            raise UnknownPrimitive("behavior", self._behavior_names[unknown], self.BEHAVIORS)
        self._values_tick = -1  # `attached` may have changed

    # ---- time step ----------------------------------------------------------------------------

    def advance(self) -> None:
        """One fixed time step of every run."""
        c = self.config
        R, N, B = self.runs, self.agents_per_run, self.boxes
        if self._release_rule:
            self._collect_released()
        # Under the release rule no box arrives: a radius nothing is within.
        arrival_radius = -1.0 if self._release_rule else c.deposit_radius
        stepping = k.prepare_step(self.heading, self.turn, self.forward, self.attached,
                                  self.position, c.speed, c.arena, R, N, B, self.box_size,
                                  self.box_position, self.box_radius, self.arrived,
                                  self.deposit, c.dt, self._velocity, self._pulling,
                                  CONTACT_MARGIN, self._dirty, self._write,
                                  self._active, self._idle, self._idle_steps,
                                  self._stepping, WRITE_BODY_BY_BODY,
                                  self._space_order, self._space_velocity, self._step_plan,
                                  self._writes, self._write_velocity,
                                  self._trig_heading, self._cos_heading, self._sin_heading,
                                  c.mechanics.wall == "turn", self._nudge, self._offset,
                                  self._enough)
        new_position = self.box_position
        if stepping:
            new_position = self.box_position.copy()
            self._physics(stepping, new_position)
        if self.tick >= self._history.shape[1]:
            grown = np.zeros((R, 2 * self._history.shape[1]), dtype=np.int64)
            grown[:, :self._history.shape[1]] = self._history
            self._history = grown
        due = np.flatnonzero(self.arrived) if B else ()
        if len(due):  # boxes that arrived last tick: collected between following and arriving
            k.finish_step(R, N, B, self.attached, self.position, self.box_position,
                          new_position, c.arena, self.deposit, arrival_radius, self.arrived,
                          self.forward, self.turn, self._chunk, self._chunk_used, self.draw,
                          self._history, self.tick, self.collected, True, False, self._nudge)
            for index in due:  # a few per run: box by box is fine
                self._collect(int(index) // B, int(index) % B)
            self._refill()  # placing a box put its run's generator back: new numbers
        refill = k.finish_step(R, N, B, self.attached, self.position, self.box_position,
                               new_position, c.arena, self.deposit, arrival_radius,
                               self.arrived, self.forward, self.turn, self._chunk,
                               self._chunk_used, self.draw, self._history, self.tick,
                               self.collected, not len(due), True, self._nudge)
        if refill:
            self._refill()
        self.tick += 1
        self.invalidate()

    def _collect_released(self) -> None:
        """The release rule (``collection = "release"``, the authors' Box.decrementAttachment):
        a box let go of since the last step is collected if it is within ``collect_radius`` of
        the deposit, measured to the box as every distance is (its edge, or its corner point).
        A box let go of farther away has only lost a holder."""
        let_go = np.flatnonzero(self._released)
        if not len(let_go):
            return
        self._released[:] = False
        B = self.boxes
        position, radius = self.reference_points()
        reach = self.config.mechanics.collect_radius
        collected = False
        for index in let_go:  # a few a tick: box by box is fine
            run, box = int(index) // B, int(index) % B
            gap = max(float(np.linalg.norm(position[index] - self.deposit)) - radius[box], 0.0)
            if gap <= reach:
                self._collect(run, box)
                collected = True
        if collected:
            self._refill()  # placing a box put its run's generator back: new numbers

    def _refill(self) -> None:
        """The runs whose RandomDraw numbers run out next tick get the next chunk."""
        N = self.agents_per_run
        for run in np.flatnonzero(self._chunk_used + N > self._chunk.shape[1]):
            self._sync_rng(run)
            self._chunk_state[run] = self.rngs[run].bit_generator.state
            self._chunk[run] = self.rngs[run].random(self._chunk.shape[1])
            self._chunk_used[run] = 0

    def _sync_rng(self, run: int) -> None:
        """Put run ``run``'s generator where drawing one tick at a time would have left it
        (just after the numbers RandomDraw used), and forget the rest of the chunk."""
        state = self._chunk_state[run]
        if state is not None:
            bits = self.rngs[run].bit_generator
            bits.state = state
            bits.advance(int(self._chunk_used[run]))
            self._chunk_state[run] = None
            self._chunk_used[run] = self._chunk.shape[1]

    def _collect(self, run: int, box: int) -> None:
        """Box ``box`` arrived last tick: whoever still holds it lets go, it is counted, and a
        new box of its size replaces it at a random free place."""
        N, B = self.agents_per_run, self.boxes
        holders = self.attached[run * N:(run + 1) * N]
        holders[holders == box] = -1
        self.collected[run] += 1
        others = np.flatnonzero(np.arange(B) != box)
        self.set_box(run, box, self._free_place(run, box, placed=others))

    # ---- metrics ------------------------------------------------------------------------------

    def history(self, run: int) -> np.ndarray:
        """Boxes collected by the end of each tick so far, in run ``run``."""
        return self._history[run, :self.tick].copy()


class ForageWorld:
    """One run of the foraging world, as the reference interpreter sees it (module doc)."""

    name = "forage"

    # What it implements, as published for `hitab validate` (worlds/registry.py).
    FEATURES = tuple(FORAGE.features)
    BEHAVIORS = tuple(FORAGE.behaviors)
    TARGETS = FORAGE.targets
    CONTROLLER_FEATURES = tuple(FORAGE.controller_features)

    def __init__(self, config: ForageConfig | None = None, *,
                 seed: int | np.random.SeedSequence | None = None):
        config = config or ForageConfig()
        self._bind(ForageRuns(config, [config.seed if seed is None else seed]), 0)

    def _bind(self, runs: ForageRuns, run: int) -> None:
        self.runs = runs
        self.run = run
        N, B = runs.agents_per_run, runs.boxes
        self._agents = slice(run * N, (run + 1) * N)
        self._boxes = slice(run * B, (run + 1) * B)
        self.config = runs.config
        self.deposit = runs.deposit
        self.box_size = runs.box_size
        self.box_radius = runs.box_radius
        self.seed_sequence = runs.seed_sequences[run]
        self._local_targets = np.array([TARGET_KINDS[t] for t in PROTOCOL_TARGETS],
                                       dtype=np.int64)

    # Run r's rows of the batch's arrays: views, so writing through them changes the run.
    position = property(lambda self: self.runs.position[self._agents])
    heading = property(lambda self: self.runs.heading[self._agents])
    attached = property(lambda self: self.runs.attached[self._agents])
    box_position = property(lambda self: self.runs.box_position[self._boxes])
    arrived = property(lambda self: self.runs.arrived[self._boxes])
    _draw = property(lambda self: self.runs.draw[self._agents])
    @property
    def rng(self) -> np.random.Generator:
        """The run's generator, where one tick at a time would have left it."""
        self.runs._sync_rng(self.run)
        return self.runs.rngs[self.run]

    space = property(lambda self: self.runs.spaces[self.run])
    bodies = property(lambda self: self.runs.bodies[self.run])
    tick = property(lambda self: self.runs.tick)
    resamples = property(lambda self: int(self.runs.resamples[self.run]))
    history = property(lambda self: self.runs.history(self.run).tolist())

    @property
    def collected(self) -> int:
        return int(self.runs.collected[self.run])

    @property
    def agent_count(self) -> int:
        return self.config.agents

    def positions(self, agents: np.ndarray) -> np.ndarray:
        """Where ``agents`` are (rows of x, y): what controllers' ``closest(...)`` measures."""
        return self.position[np.asarray(agents, dtype=np.int64)].copy()

    # ---- features -----------------------------------------------------------------------------

    def _target_code(self, target: str) -> int:
        if target in TARGET_KINDS:
            return PROTOCOL_TARGETS.index(target)
        if target.startswith("agent:"):  # another agent, as controllers' derived targets name it
            other = int(target.split(":", 1)[1])
            if not 0 <= other < self.agent_count:
                raise UnknownPrimitive("target", target, self.TARGETS)
            return len(PROTOCOL_TARGETS) + other
        raise UnknownPrimitive("target", target, self.TARGETS)

    def feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> np.ndarray:
        """``name(arguments)`` for ``agents``. Computed once per tick for every agent of the run
        and then indexed: the reference interpreter asks agent by agent."""
        agents = np.asarray(agents, dtype=np.int64)
        runs = self.runs
        if runs._values_tick != runs.tick:
            for cache in runs._values:
                cache.clear()
            runs._values_tick = runs.tick
        cache = runs._values[self.run]
        key = (name, tuple(arguments))
        values = cache.get(key)
        if values is None:
            code = FEATURE_CODES.get(name)
            if code is None:
                raise UnknownPrimitive("feature", name, self.FEATURES)
            target = 0
            if code in (k.F_DISTANCE, k.F_DIRECTION, k.F_HOLDING):
                given = str(arguments[0])
                if code == k.F_HOLDING and given not in TARGET_KINDS \
                        and not given.startswith("agent:"):
                    target = -1  # holding the box of a non-agent: never
                else:
                    target = self._target_code(given)
            values = np.zeros((self.agent_count, 1))
            if target >= 0:
                rows = np.arange(self._agents.start, self._agents.stop, dtype=np.int64)
                runs.compute(np.array([code]), np.zeros(1, dtype=np.int64),
                             np.array([float(target)]), rows, np.zeros(len(rows), np.int64),
                             len(PROTOCOL_TARGETS), self._local_targets, np.zeros((1, 1)),
                             values, False)
            values = cache[key] = values[:, 0]
        return values[agents]

    def controller_feature(self, name: str, arguments: Arguments, agents: np.ndarray) -> float:
        """A world-provided controller feature over ``agents``, all the agents below the
        controller (hitab_dsl/runtime/hierarchy.py, H1). ``NeedsHelp``: some agent of
        ``agents`` holds a box whose size exceeds ``len(agents)`` (the group cannot pull it
        alone). ``ShareAtHeldBox``: the largest share of ``agents`` that can see one box held
        by one of them (0 when none holds a box) — how far the group has gathered at it."""
        code = CONTROLLER_CODES.get(name)
        if code is None:
            raise UnknownPrimitive("controller feature", name, self.CONTROLLER_FEATURES)
        members = np.asarray(agents, dtype=np.int64) + self._agents.start
        out = np.zeros(1)
        runs = self.runs
        position, radius = runs.reference_points()
        k.controller_values(code, members, np.array([0, len(members)], dtype=np.int64),
                            np.array([self.run], dtype=np.int64), runs.boxes, runs.attached,
                            runs.position, runs.box_size, position, radius,
                            self.config.sight, out)
        return float(out[0])

    # ---- behaviors ----------------------------------------------------------------------------

    def act(self, behavior: str, arguments: Arguments, agents: np.ndarray) -> None:
        code = BEHAVIOR_CODES.get(behavior)
        if code is None:
            raise UnknownPrimitive("behavior", behavior, self.BEHAVIORS)
        rows = np.asarray(agents, dtype=np.int64) + self._agents.start
        runs = self.runs
        runs.geometry()
        k.act(rows, np.zeros(len(rows), dtype=np.int64), np.array([code], dtype=np.int64),
              runs.agents_per_run, runs.boxes, self.config.turn_rate, self.config.grab,
              runs.forward, runs.turn, runs.attached, runs.nearest, runs.nearest_edge,
              runs._released, runs.position, runs.box_position, runs._offset)
        if code in (k.B_GRAB, k.B_RELEASE):
            runs._values_tick = -1  # `attached` changes now

    # ---- time step ----------------------------------------------------------------------------

    def advance(self) -> None:
        if self.runs.runs != 1:
            raise RuntimeError("this run belongs to a batch of several: advance the batch "
                               "(ForageRuns.advance) to step them together")
        self.runs.advance()

    def pulling(self) -> np.ndarray:
        """How many attached agents pull each box this tick (those performing Forward)."""
        runs = self.runs
        forward = runs.forward[self._agents]
        attached = self.attached
        holders = attached[forward & (attached >= 0)]
        return np.bincount(holders, minlength=runs.boxes)

    # ---- set-ups for tests, demos and notebooks -----------------------------------------------

    def place_agents(self, agents, positions, headings=None) -> None:
        """Put ``agents`` at ``positions`` (clipped to the arena), optionally with ``headings``."""
        agents = np.asarray(agents, dtype=np.int64)
        self.position[agents] = np.clip(np.asarray(positions, dtype=float), 0.0,
                                        self.config.arena)
        if headings is not None:
            self.heading[agents] = headings
        self.runs.invalidate()

    def place_box(self, box: int, position) -> None:
        """Move ``box`` (at rest) to ``position``; no overlap check."""
        self.runs.set_box(self.run, box, position)

    # ---- metrics ------------------------------------------------------------------------------

    def collected_over_time(self) -> np.ndarray:
        """Boxes collected by the end of each tick so far (the paper's Figures 5-7 metric)."""
        return self.runs.history(self.run)

    def state_digest(self) -> str:
        """A hash of the world's state arrays, for reproducibility checks."""
        h = hashlib.sha256()
        for array in (self.position, self.heading, self.attached, self.box_position):
            h.update(np.ascontiguousarray(array).tobytes())
        h.update(str(self.collected).encode())
        return h.hexdigest()
