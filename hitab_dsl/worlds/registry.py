"""Which worlds exist, what each implements, and the check of a library against its world.

A world publishes its primitives as data — names, parameter kinds, feature types — so that
``hitab validate`` can tell, before anything runs, that a library declares a behavior, feature
or target its world does not implement, or implements with another signature (BAD-INPUTS 23).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hitab_dsl.diagnostics import Diagnostic, did_you_mean
from hitab_dsl.model import model as m


@dataclass(frozen=True)
class WorldSpec:
    name: str
    features: dict[str, tuple[tuple[str, ...], str]]  # name -> (parameter kinds, type)
    behaviors: dict[str, tuple[str, ...]]  # name -> parameter kinds
    targets: tuple[str, ...]
    controller_features: dict[str, str] = field(default_factory=dict)  # name -> type
    implementations: tuple[str, ...] = ()  # the classes that implement it


FORAGE = WorldSpec(
    name="forage",
    features={
        "DistanceTo": (("target",), "continuous"),
        "DirectionTo": (("target",), "angle"),
        "ICanSeeABox": ((), "boolean"),
        "IAmAttachedToABox": ((), "boolean"),
        "AttachedBoxSize": ((), "continuous"),
        "HoldingTheBoxOf": (("target",), "boolean"),
        "RandomDraw": ((), "continuous"),
    },
    behaviors={"Forward": (), "RotateLeft": (), "RotateRight": (), "GrabBox": (),
               "ReleaseBox": (), "ReleaseBoxAndFinish": (), "Done": ()},
    targets=("Deposit", "NearestVisibleBox"),
    controller_features={"NeedsHelp": "boolean", "ShareAtHeldBox": "continuous"},
    implementations=("hitab_dsl.worlds.forage.ForageWorld", "hitab_dsl.worlds.tiny.TinyWorld"),
)

PATROL = WorldSpec(
    name="patrol",
    features={
        "FrontLeft": ((), "continuous"),
        "FrontRight": ((), "continuous"),
        "Rear": ((), "continuous"),
        "X": (("target",), "continuous"),
        "Size": (("target",), "continuous"),
    },
    behaviors={"Forwards": (), "Backwards": (), "Left": (), "Right": (), "Stop": (),
               "Done": ()},
    targets=("Teammate", "Intruder", "Boss", "HomeBase"),
    implementations=("hitab_dsl.worlds.patrol.PatrolWorld",),
)

WORLDS: dict[str, WorldSpec] = {FORAGE.name: FORAGE, PATROL.name: PATROL}


def check_library(library: m.Library) -> list[Diagnostic]:
    """Diagnostics for every primitive the library declares that its world lacks or implements
    differently. A library naming no world, or a world not implemented yet, gets none."""
    spec = WORLDS.get(library.world or "")
    if spec is None:
        return []
    out: list[Diagnostic] = []
    world = f"world `{spec.name}`"
    for name, behavior in library.behaviors.items():
        expected = spec.behaviors.get(name)
        kinds = tuple(p.kind for p in behavior.params)
        if expected is None:
            out.append(Diagnostic("E241", f"{world} does not implement behavior `{name}`",
                                  behavior.path, behavior.span,
                                  did_you_mean(name, spec.behaviors) or
                                  f"{world} implements: " + ", ".join(sorted(spec.behaviors))))
        elif kinds != expected:
            out.append(Diagnostic("E241", f"{world} implements behavior `{name}` with parameters "
                                  f"({', '.join(expected) or 'none'}), not "
                                  f"({', '.join(kinds) or 'none'})", behavior.path, behavior.span,
                                  "declare it as the world implements it"))
    for name, feature in library.features.items():
        if feature.source != "world":
            continue
        out.extend(_check_feature(feature, spec.features.get(name), spec.features, world))
    for name, target in library.targets.items():
        if name not in spec.targets:
            out.append(Diagnostic("E241", f"{world} has no target `{name}`", target.path,
                                  target.span, did_you_mean(name, spec.targets) or
                                  f"{world} has: " + ", ".join(spec.targets)))
    for controller in library.controllers.values():
        for feature in controller.features.values():
            if feature.source != "world":
                continue
            kind = spec.controller_features.get(feature.name)
            expected = ((), kind) if kind is not None else None
            out.extend(_check_feature(feature, expected,
                                      {k: ((), v) for k, v in spec.controller_features.items()},
                                      world, controller=True))
    return out


def _check_feature(feature: m.FeatureDef, expected: tuple[tuple[str, ...], str] | None,
                   known: dict, world: str, controller: bool = False) -> list[Diagnostic]:
    what = "controller feature" if controller else "feature"
    if expected is None:
        return [Diagnostic("E241", f"{world} does not implement {what} `{feature.name}`",
                           feature.path, feature.span, did_you_mean(feature.name, known) or
                           f"{world} implements: " + ", ".join(sorted(known)))]
    kinds = tuple(p.kind for p in feature.params)
    if kinds != expected[0] or feature.kind != expected[1]:
        params = ", ".join(expected[0])
        return [Diagnostic("E241", f"{world} implements {what} `{feature.name}` as "
                           f"{feature.name}({params}): {expected[1]}, not "
                           f"{feature.name}({', '.join(kinds)}): {feature.kind}", feature.path,
                           feature.span, "declare it as the world implements it")]
    return []
