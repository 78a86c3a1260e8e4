"""The foraging world and the hand-coded Forage behavior written in Mesa 3, as a user of Mesa
would write them: the baseline benchmarks/engine.py compares the batched engine with.

Same world as hitab_dsl.worlds.forage (paper section 5): point agents in a walled square arena,
boxes needing ``size`` pullers, a deposit in the middle; the same speeds, sight, grab range and
box sizes from the same TOML config. Boxes live in their own ``ContinuousSpace`` so an agent's
neighbour query looks at boxes only. The Forage automaton of library/forage/forager.hfa is
written out as Python (Wander's random runs and turns, ReturnWithBox with its Goto(X) servo,
the done/failed returns). What it leaves out: pymunk (a box moves straight to the deposit and
does not collide with other boxes), and the HFA machinery (there is nothing to train here).
Both are in the engine's favour to count against it only in the physics: the engine's world
does more per step.

    .venv/bin/python benchmarks/mesa_forage.py             # exp3 (625 agents), 200 steps
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

try:
    import mesa
    from mesa.space import ContinuousSpace
except ImportError:  # pragma: no cover - the benchmark-only extra
    sys.exit("Mesa is a benchmark-only extra: .venv/bin/pip install -e '.[bench]' "
             "(or bash tools/bootstrap.sh bench)")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from hitab_dsl.worlds.config import load_config  # noqa: E402

MISSING = 320.0


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Box(mesa.Agent):
    def __init__(self, model: "ForageModel", size: int, radius: float):
        super().__init__(model)
        self.size = size
        self.radius = radius
        self.pullers: list["Forager"] = []
        self.holders: set["Forager"] = set()


class Forager(mesa.Agent):
    """Forage (Search: Wander | Fetch: ReturnWithBox) as plain Python states."""

    def __init__(self, model: "ForageModel"):
        super().__init__(model)
        self.heading = model.random.uniform(-math.pi, math.pi)
        self.top = "Search"  # Forage: Search | Fetch
        self.wander = "Cruise"  # Wander: Cruise | SpinLeft | SpinRight
        self.fetch = "Approach"  # ReturnWithBox: Approach | Grab | Haul | Release | GiveUp
        self.servo = "Ahead"  # Goto: Ahead | TurnLeft | TurnRight
        self.held: Box | None = None
        self.raised: str | None = None

    # -- features ------------------------------------------------------------------------------

    def nearest_box(self) -> tuple[Box | None, float]:
        model = self.model
        near = model.box_space.get_neighbors(self.pos, model.sight + model.max_radius)
        best, best_edge = None, math.inf
        for box in near:
            edge = math.dist(self.pos, box.pos) - box.radius
            if edge < best_edge:
                best, best_edge = box, edge
        if best is None or best_edge > model.sight:
            return None, MISSING
        return best, max(best_edge, 0.0)

    def bearing_to(self, point) -> float:
        return wrap(math.atan2(point[1] - self.pos[1], point[0] - self.pos[0]) - self.heading)

    # -- the automaton -------------------------------------------------------------------------

    def step(self) -> None:
        box, to_box = self.nearest_box()
        sees = box is not None
        if self.top == "Search":
            if sees:
                self.top, self.fetch, self.servo = "Fetch", "Approach", "Ahead"
        elif self.raised in ("done", "failed"):
            self.top, self.wander = "Search", "Cruise"
        self.raised = None
        if self.top == "Search":
            self._wander()
        else:
            self._return_with_box(box, sees, to_box)

    def _wander(self) -> None:
        draw = self.model.random.random()
        if self.wander == "Cruise":
            if draw < 0.001:
                self.wander = "SpinLeft"
            elif draw < 0.002:
                self.wander = "SpinRight"
        elif draw < 0.05:
            self.wander = "Cruise"
        self.act({"Cruise": "Forward", "SpinLeft": "Left", "SpinRight": "Right"}[self.wander])

    def _return_with_box(self, box, sees: bool, to_box: float) -> None:
        model = self.model
        home = math.dist(self.pos, model.deposit)
        attached = self.held is not None
        if self.fetch == "Approach":
            if attached:
                self.fetch = "Haul"
            elif not sees:
                self.fetch = "GiveUp"
            elif to_box < 4:
                self.fetch = "Grab"
        elif self.fetch == "Grab":
            self.fetch = "Haul" if attached else "Approach"
        elif self.fetch == "Haul":
            if home < 3:
                self.fetch = "Release"
            elif not attached:
                self.fetch = "Approach"
        if self.fetch == "Approach":
            self._goto(box.pos if sees else None)
        elif self.fetch == "Grab":
            if box is not None and to_box <= model.grab and self.held is None:
                self.held = box
                box.holders.add(self)
            self.fetch = "Approach"  # a once behavior: back to deciding next tick
        elif self.fetch == "Haul":
            self._goto(model.deposit)
        elif self.fetch == "Release":
            self.release()
            self.raised, self.fetch = "done", "Approach"
        else:  # GiveUp: forward, raise failed
            self.act("Forward")
            self.raised, self.fetch = "failed", "Approach"

    def _goto(self, point) -> None:
        bearing = self.bearing_to(point) if point is not None else 0.0
        if self.servo == "Ahead":
            if bearing > 0.3:
                self.servo = "TurnLeft"
            elif bearing < -0.3:
                self.servo = "TurnRight"
        elif self.servo == "TurnLeft" and bearing <= 0.05:
            self.servo = "Ahead"
        elif self.servo == "TurnRight" and bearing >= -0.05:
            self.servo = "Ahead"
        self.act({"Ahead": "Forward", "TurnLeft": "Left", "TurnRight": "Right"}[self.servo])

    # -- acting ----------------------------------------------------------------------------------

    def release(self) -> None:
        if self.held is not None:
            self.held.holders.discard(self)
            self.held = None

    def act(self, behavior: str) -> None:
        model = self.model
        if behavior == "Left":
            self.heading = wrap(self.heading + model.turn_rate)
        elif behavior == "Right":
            self.heading = wrap(self.heading - model.turn_rate)
        elif self.held is not None:
            self.held.pullers.append(self)
        else:
            x = min(max(self.pos[0] + model.speed * math.cos(self.heading), 0.0), model.edge)
            y = min(max(self.pos[1] + model.speed * math.sin(self.heading), 0.0), model.edge)
            model.space.move_agent(self, (x, y))


class ForageModel(mesa.Model):
    def __init__(self, config, seed: int = 0):
        super().__init__(seed=seed)
        c = config
        self.arena, self.speed, self.turn_rate = c.arena, c.speed, c.turn_rate
        self.edge = c.arena * (1 - 1e-12)  # Mesa's space is [0, arena): clip just inside
        self.sight, self.grab = c.sight, c.grab
        self.deposit = tuple(c.deposit_point)
        self.deposit_radius = c.deposit_radius
        self.space = ContinuousSpace(c.arena, c.arena, torus=False)
        self.box_space = ContinuousSpace(c.arena, c.arena, torus=False)
        self.collected = 0
        self.boxes = []
        for kind in c.boxes:
            for _ in range(kind.count):
                box = Box(self, kind.size, c.box_radius(kind.size))
                self.box_space.place_agent(box, self._free_place(box.radius))
                self.boxes.append(box)
        self.max_radius = max((b.radius for b in self.boxes), default=0.0)
        self.foragers = []
        for _ in range(c.agents):
            agent = Forager(self)
            self.space.place_agent(agent, (self.random.uniform(0, c.arena),
                                           self.random.uniform(0, c.arena)))
            self.foragers.append(agent)

    def _free_place(self, radius: float):
        while True:
            point = (self.random.uniform(radius, self.arena - radius),
                     self.random.uniform(radius, self.arena - radius))
            if math.dist(point, self.deposit) - radius > self.deposit_radius + self.grab + 1:
                return point

    def step(self) -> None:
        for box in self.boxes:
            box.pullers = []
        self.agents_by_type[Forager].do("step")
        for box in self.boxes:
            if len(box.pullers) >= box.size:
                dx, dy = self.deposit[0] - box.pos[0], self.deposit[1] - box.pos[1]
                distance = math.hypot(dx, dy)
                if distance > 0:
                    scale = min(self.speed, distance) / distance
                    self.box_space.move_agent(box, (box.pos[0] + dx * scale,
                                                    box.pos[1] + dy * scale))
                    for agent in box.holders:
                        self.space.move_agent(agent, (
                            min(max(agent.pos[0] + dx * scale, 0.0), self.edge),
                            min(max(agent.pos[1] + dy * scale, 0.0), self.edge)))
            if box.holders and math.dist(box.pos, self.deposit) <= self.deposit_radius + \
                    box.radius:
                for agent in list(box.holders):
                    agent.release()
                self.collected += 1
                self.box_space.move_agent(box, self._free_place(box.radius))


def agent_steps_per_second(config, steps: int, seed: int = 0) -> tuple[float, int]:
    """(agent-steps per second over ``steps`` steps after 20 of warm-up, boxes collected)."""
    model = ForageModel(config, seed=seed)
    for _ in range(20):
        model.step()
    start = time.process_time()  # CPU time: the same clock as benchmarks/engine.py
    for _ in range(steps):
        model.step()
    elapsed = time.process_time() - start
    return config.agents * steps / elapsed, model.collected


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "library" / "forage" / "worlds" /
                                                "exp3.toml"))
    parser.add_argument("--steps", type=int, default=200)
    args = parser.parse_args(argv)
    config = load_config(args.config)
    rate, collected = agent_steps_per_second(config, args.steps)
    print(f"Mesa {mesa.__version__}, {config.name} ({config.agents} agents), {args.steps} "
          f"steps: {rate:,.0f} agent-steps/s ({1e3 * config.agents / rate:.2f} ms per step), "
          f"{collected} collected")
    return 0


if __name__ == "__main__":
    sys.exit(main())
