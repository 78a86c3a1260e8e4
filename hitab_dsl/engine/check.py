"""Both engines on the same runs, record for record: the batched engine's exactness check.

``compare`` runs one HFA or layout of a library in a world on the reference interpreter and on
the batched engine, with the same seeds, and returns the first tick where anything differs
(every agent's stack, states entered, feature vectors, behavior, arguments and flags, every
controller's stack and features, and the world's state at the end). ``shipped_cases`` lists
every HFA and layout of every library folder under ``library/``, hand-coded and with every
trained HFA standing in for the one it was trained from, each with the world it runs in.

::

    python -m hitab_dsl.engine.check                    # every shipped case, 2,000 ticks
    python -m hitab_dsl.engine.check --ticks 500 --only forage
    python -m hitab_dsl.engine.check --specialize       # each plan's pass written out
    python -m hitab_dsl.engine.check --only forage --mechanics box_reference=corner \
        full_boxes_visible=false                        # the forage worlds' [mechanics]

prints one line per case and exits 1 if any differs. CI runs it in full (``.ci/run``); the
test suite runs the same cases shorter (tests/test_engine.py).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from hitab_dsl.engine.engine import BatchedEngine
from hitab_dsl.model import load_library
from hitab_dsl.model import model as m
from hitab_dsl.runtime.hierarchy import HierarchyInterpreter
from hitab_dsl.runtime.interpreter import Program, ReferenceInterpreter
from hitab_dsl.worlds.config import (BoxKind, ForageConfig, Mechanics, PatrolConfig,
                                     check_config, load_world_config)
from hitab_dsl.worlds.forage import ForageRuns, ForageWorld
from hitab_dsl.worlds.patrol import PatrolWorld

ROOT = Path(__file__).resolve().parents[2]
#: What a target parameter of a top HFA is bound to in the checks, by world.
TARGET = {"forage": "NearestVisibleBox", "patrol": "Intruder"}


@dataclass(frozen=True)
class Case:
    library: str  # the library folder's name
    label: str  # "hand" or "trained"
    kind: str  # "hfa" or "layout"
    name: str
    agents: int  # 0: an agent HFA, run in a small world

    @property
    def id(self) -> str:
        return f"{self.library}-{self.label}-{self.name}"


def trained_stand_ins(library: m.Library) -> dict[str, str]:
    """Every trained HFA standing in for the one it was trained from (``XTrained`` for ``X``)."""
    every = library.all_hfas()
    return {name[:-len("Trained")]: name for name in every
            if name.endswith("Trained") and name[:-len("Trained")] in every}


def shipped_cases(root: Path = ROOT / "library") -> list[Case]:
    cases = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and any(p.glob("*.hfa"))):
        library = load_library(folder)
        stand_ins = trained_stand_ins(library)
        for label in ("hand", "trained"):
            for name in sorted(library.hfas):
                # With the stand-ins, only the HFAs that run trained ones below them differ
                # from what the hand-coded pass runs already.
                if label == "trained" and (name in stand_ins or name.endswith("Trained")):
                    continue
                cases.append(Case(folder.name, label, "hfa", name, 0))
            for name in sorted(library.layouts):
                cases.append(Case(folder.name, label, "layout", name,
                                  library.layouts[name].agents))
    return cases


def world_config(library: str, agents: int, root: Path = ROOT / "library"):
    """The world a case runs in: the library's own config with that many agents (the
    experiments', the patrol room), else a small forage world sized for them."""
    paths = sorted((root / library / "worlds").glob("*.toml"),
                   key=lambda p: (p.stem != library, p.name))  # `<library>.toml` first
    for path in paths:
        config = load_world_config(path)
        count = config.robots if isinstance(config, PatrolConfig) else config.agents
        if count == agents or (agents == 0 and isinstance(config, PatrolConfig)):
            return config
    n = agents or 6
    boxes = (BoxKind(5, 2), BoxKind(n, 1)) if n >= 10 else (BoxKind(1, 4), BoxKind(2, 2))
    return ForageConfig(name=f"check-{n}", arena=round(20 * math.sqrt(n) + 40), agents=n,
                        boxes=boxes)


def _world(config, seed):
    if isinstance(config, PatrolConfig):
        return PatrolWorld(config, seed=seed)
    return ForageWorld(config, seed=seed)


def compare(program: Program, config, *, hfa: str | None = None,
            arguments: dict | None = None, layout: str | None = None, seed: int = 11,
            ticks: int = 2000, specialize: bool = False) -> str | None:
    """Run both engines ``ticks`` ticks; None when every record agrees, else what differed.
    ``specialize``: the batched engine runs the pass written out for the plan (specialize.py)
    where the world has a fused pass (the foraging world)."""
    from hitab_dsl.engine.simulation import run_seeds

    (world_seed, decisions), = run_seeds(seed, 1)
    reference_world = _world(config, world_seed)
    if layout is not None:
        reference = HierarchyInterpreter(program, layout, reference_world, seed=decisions)
        kwargs: dict = {"layout": layout}
    else:
        reference = ReferenceInterpreter(program, hfa, reference_world,
                                         arguments=arguments or {}, seed=decisions)
        kwargs = {"hfa": hfa, "arguments": arguments or {}}
    batch = (_world(config, world_seed) if isinstance(config, PatrolConfig)
             else ForageRuns(config, [world_seed]))
    specialize = specialize and isinstance(batch, ForageRuns)
    engine = BatchedEngine(program, batch, seeds=[decisions], record=True,
                           specialize=specialize, **kwargs)
    if specialize and not engine.specialized:  # a fallback would check the general pass
        return "the pass was not written out for this plan (see the warning)"
    for tick in range(ticks):
        expected = reference.step()
        got = engine.step()[0]  # type: ignore[index]
        if got != expected:
            return f"tick {tick}:\nbatched   {got}\nreference {expected}"
    world = batch if isinstance(batch, PatrolWorld) else batch.world(0)
    if world.state_digest() != reference_world.state_digest():
        return f"the worlds differ after {ticks} ticks"
    return None


def check_case(case: Case, ticks: int, root: Path = ROOT / "library",
               specialize: bool = False, mechanics: Mechanics | None = None) -> str | None:
    """One case; ``mechanics``: the forage world's ``[mechanics]`` options to run it under."""
    library = load_library(root / case.library)
    program = Program(library, substitute=trained_stand_ins(library)
                      if case.label == "trained" else {})
    config = world_config(case.library, case.agents, root)
    if mechanics is not None and isinstance(config, ForageConfig):
        config = dataclasses.replace(config, mechanics=mechanics)
    if case.kind == "layout":
        return compare(program, config, layout=case.name, ticks=ticks, specialize=specialize)
    hfa = library.hfa(case.name)
    arguments = {p.name: TARGET.get(case.library, sorted(library.targets)[0])
                 for p in hfa.params}
    return compare(program, config, hfa=case.name, arguments=arguments, ticks=ticks,
                   specialize=specialize)


def parse_mechanics(settings: Sequence[str]) -> tuple[Mechanics | None, list[str]]:
    """``key=value`` settings as a forage config's ``[mechanics]`` table, checked as a config
    is: (the options, or None and the errors). A bare word is a string (``start=deposit``)."""
    lines = []
    for setting in settings:
        key, equals, value = setting.partition("=")
        if not equals:
            return None, [f"--mechanics {setting!r}: give key=value, e.g. start=deposit"]
        value = value.strip()
        if re.fullmatch(r"[A-Za-z_]\w*", value) and value not in ("true", "false"):
            value = f'"{value}"'
        lines.append(f"{key.strip()} = {value}")
    config, diagnostics = check_config("[mechanics]\n" + "\n".join(lines) + "\n",
                                       "--mechanics")
    if config is None:
        return None, [f"--mechanics: {d.code} {d.message}" + (f" ({d.hint})" if d.hint else "")
                      for d in diagnostics]
    return config.mechanics, []


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hitab_dsl.engine.check",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per case (2000)")
    parser.add_argument("--only", default=None, help="cases whose id contains this")
    parser.add_argument("--specialize", action="store_true",
                        help="the batched engine runs each plan's pass written out (the "
                             "foraging world's cases; a compile per plan the first time)")
    parser.add_argument("--mechanics", nargs="+", default=None, metavar="KEY=VALUE",
                        help="run the forage worlds with these [mechanics] options "
                             "(docs/worlds.md), e.g. collection=release start=deposit")
    args = parser.parse_args(argv)
    mechanics, errors = parse_mechanics(args.mechanics) if args.mechanics else (None, [])
    if errors:
        print("\n".join(errors), file=sys.stderr)
        return 2
    cases = [c for c in shipped_cases() if args.only is None or args.only in c.id]
    failed = 0
    for case in cases:
        start = time.perf_counter()
        difference = check_case(case, args.ticks, specialize=args.specialize,
                                mechanics=mechanics)
        seconds = time.perf_counter() - start
        config = world_config(case.library, case.agents)
        agents = config.robots if isinstance(config, PatrolConfig) else config.agents
        status = "same" if difference is None else "DIFFERENT"
        print(f"{case.id:55s} {case.kind:6s} {agents:4d} agents {args.ticks:6d} ticks "
              f"{status:9s} {seconds:6.1f} s", flush=True)
        if difference is not None:
            failed += 1
            print("  " + difference.replace("\n", "\n  "), flush=True)
    print(f"{len(cases)} cases, {args.ticks} ticks each: {len(cases) - failed} the same, "
          f"{failed} different")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
