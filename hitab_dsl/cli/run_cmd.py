"""`hitab run CONFIG --library LIB (--hfa NAME | --layout NAME) [--steps N] [--seed S]
[--render OUT] [--every K] [--engine batched|reference] [--specialize auto|yes|no]`.

The config's ``world`` key picks the world: the foraging world (the default) or the patrol
world (``world = "patrol"``). Runs one agent HFA on every agent (``--hfa``: each agent on its
own, no controllers), or a hierarchy layout of the library (``--layout``: controllers over
groups of agents; the world's agent count must be the layout's), through
:class:`~hitab_dsl.engine.simulation.Simulation`: on the batched engine by default, or on the
reference interpreter with ``--engine reference`` (or when the batched engine cannot run the
library: said once on standard error, with the reason). Both give the same run.
``--specialize`` (auto by default) runs the batched engine's pass written out for this library
(hitab_dsl.engine.specialize): the same run, faster, after a compile the first time. It prints a
progress line every 10% (standard error) and the metric (standard output):
for the foraging world the boxes collected at the end and the collected-over-time at 10 evenly
spaced ticks; for the patrol world the intruders captured, each one's time to capture, the
boss's visits and the captured-over-time. ``--render`` writes a picture of the final state
(``.png``) or an animation of frames recorded every ``--every`` ticks, the first at tick 0
(``.gif``; ``.mp4`` needs ffmpeg).

Seeds: ``--seed`` (default: the config's ``seed``) is the master seed; the run is its run 0
(:func:`~hitab_dsl.engine.simulation.run_seeds`: the master's first child, spawned into the
world's seed and the decisions').

Exit codes: 0 ran, 1 errors (config, library, a fault while running, ffmpeg missing for .mp4),
2 usage (an unknown or non-runnable HFA, an unknown layout, both or neither of --hfa and
--layout, a bad --render suffix). A layout whose agent count differs from the world's
is 1.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import click

from hitab_dsl.cli.common import (InputPath, library_around, load_usable_library,
                                  print_diagnostics)

RENDER_FORMATS = (".png", ".gif", ".mp4")
DEFAULT_STEPS = 1000


def _specialize(choice: str, agent_steps: int, is_patrol: bool) -> bool | str:
    """--specialize as Simulation's ``specialize``: auto writes out a pass only where the world
    has one to write (the foraging world) and the run repays the compile."""
    from hitab_dsl.engine.specialize import worth_specializing

    if choice == "auto":
        return True if not is_patrol and worth_specializing(agent_steps) else "cached"
    return choice == "yes"


def metric_ticks(steps: int, points: int = 10) -> list[int]:
    """``points`` evenly spaced ticks in 1..steps, the last being ``steps`` (no duplicates)."""
    ticks = sorted({max(1, round(steps * (i + 1) / points)) for i in range(points)})
    return [t for t in ticks if t <= steps]


@click.command("run")
@click.argument("config_path", metavar="CONFIG", type=InputPath(exists=True, dir_okay=False))
@click.option("--library", "library_path", default=None, type=InputPath(exists=True),
              metavar="LIB", help="The behavior library (a folder or .hfa file); default: the "
              "library folder the config is in (library/forage for "
              "library/forage/worlds/exp1.toml).")
@click.option("--hfa", "hfa_name", default=None, metavar="NAME",
              help="The agent HFA every agent runs on its own (`Forage`).")
@click.option("--layout", "layout_name", default=None, metavar="NAME",
              help="A hierarchy layout of the library to run, controllers and agents "
                   "(`Groups10x5`); its agent count must be the world's. Not with --hfa.")
@click.option("--steps", type=click.IntRange(min=1), default=DEFAULT_STEPS, show_default=True,
              help="Ticks to run (the config's experiment.steps is for full experiments).")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Master seed (default: the config's seed).")
@click.option("--render", "render_path", type=click.Path(dir_okay=False), metavar="OUT",
              help="Write a picture (.png: the final state) or an animation (.gif, .mp4).")
@click.option("--every", type=click.IntRange(min=1), default=10, show_default=True,
              help="With an animation: record a frame every K ticks.")
@click.option("--rays", is_flag=True, help="Draw each agent's sight in the render.")
@click.option("--preset", default=None, metavar="NAME",
              help="The reading of the foraging world over the config: paper (the defaults) "
              "or authors (the authors' code; docs/fidelity.md).")
@click.option("--engine", type=click.Choice(["batched", "reference"]), default=None,
              help="The batched engine (the default, where it can run the library) or the "
                   "reference interpreter; both give the same run.")
@click.option("--specialize", type=click.Choice(["auto", "yes", "no"]), default="auto",
              show_default=True,
              help="Run the batched engine's pass written out for this library (the same run, "
                   "about a fifth faster, after a 10-30 s compile the first time a machine "
                   "sees it). auto: for runs long enough to repay the compile, or when it is "
                   "compiled already.")
def run(config_path: str, library_path: str, hfa_name: str | None, layout_name: str | None,
        steps: int, seed: int | None, render_path: str | None, every: int, rays: bool,
        preset: str | None, engine: str | None, specialize: str) -> int:
    """Run an agent HFA or a hierarchy layout in a world; report its metric.

    With --hfa every agent runs its own copy of the HFA, independently. With --layout the
    layout's controllers run over groups of agents (the world must have as many agents as the
    layout: exp1 and exp2 have 50, for Swarm50, Groups10x5, TwoLevel2x5x5; exp3 has 625, for
    Swarm625, FourLevel625; the patrol world has 4 robots, for FourIndependentRobots and
    FourRobotsUnderController). Give exactly one of --hfa and --layout. Configs are in
    library/forage/worlds/ (exp1.toml, ...) and library/patrol/worlds/ (patrol.toml,
    boss.toml), layouts in each library's layouts.hfa.
    """
    from hitab_dsl.diagnostics import HitabError, did_you_mean
    from hitab_dsl.runtime.interpreter import RuntimeFault
    from hitab_dsl.runtime.protocol import UnknownPrimitive
    from hitab_dsl.worlds import patrol
    from hitab_dsl.reading import read_capped
    from hitab_dsl.worlds.config import (MAX_CONFIG_BYTES, PatrolConfig, load_world_config,
                                         preset_keys)
    from hitab_dsl.worlds.forage import PlacementError

    if (hfa_name is None) == (layout_name is None):
        raise click.UsageError("give exactly one of --hfa NAME and --layout NAME"
                               + (" (not both)" if hfa_name else ""))
    suffix = Path(render_path).suffix.lower() if render_path else None
    if render_path and suffix not in RENDER_FORMATS:
        click.echo(f"error: cannot render to `{render_path}`: the file must end in "
                   + ", ".join(RENDER_FORMATS), err=True)
        return 2
    if suffix == ".mp4":
        import shutil

        from matplotlib import rcParams

        from hitab_dsl.viz.world_plot import FFMPEG_HINT

        if shutil.which(str(rcParams["animation.ffmpeg_path"])) is None:
            click.echo(f"error: {FFMPEG_HINT}", err=True)
            return 1

    try:
        overrides = preset_keys(preset) if preset else None
    except KeyError as error:
        click.echo(f"error: --preset: {error.args[0]}", err=True)
        return 2
    try:
        config = load_world_config(config_path, overrides)
    except HitabError as error:
        try:  # the text, to show the lines in error: never a FIFO's or a device's
            text = read_capped(config_path, MAX_CONFIG_BYTES).decode("utf-8")
        except (OSError, UnicodeDecodeError):
            text = ""
        print_diagnostics(error.diagnostics, {config_path: text})
        click.echo(f"not run: {len(error.diagnostics)} error(s) in the config", err=True)
        return 1

    if library_path is None:
        library_path = library_around(config_path)
        if library_path is None:
            raise click.UsageError(f"{config_path} is not inside a library folder: give the "
                                   "library with --library LIB")
        click.echo(f"library: {library_path} (the folder the config is in; --library to "
                   "choose another)", err=True)
    lib = load_usable_library(library_path, "not run")
    if isinstance(lib, int):
        return lib
    if render_path:
        refused = _refuse_render_target(render_path, lib, config_path)
        if refused:
            return refused
    if layout_name is not None:
        if layout_name not in lib.layouts:
            hint = did_you_mean(layout_name, lib.layouts)
            click.echo(f"error: no layout `{layout_name}` in the library"
                       + (f"; {hint}" if hint else ""), err=True)
            return 2
        layout_agents = lib.layouts[layout_name].agents
        if layout_agents != config.agents:
            click.echo(f"error: layout `{layout_name}` has {layout_agents} agents but the world "
                       f"of {config_path} ({config.name}) has {config.agents}", err=True)
            return 1
    else:
        try:
            lib.hfa(hfa_name)
        except KeyError as error:
            click.echo(f"error: {error.args[0] if error.args else error}", err=True)
            return 2

    from hitab_dsl.engine.fused_sources import kernels_compiled
    from hitab_dsl.engine.simulation import Simulation

    shown_seed = config.seed if seed is None else seed
    if engine != "reference" and not kernels_compiled():
        click.echo("compiling the batched engine's kernels for this machine (once: 15-30 s) ...",
                   err=True)
    try:
        is_patrol = isinstance(config, PatrolConfig)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            sim = Simulation(lib, config, hfa=hfa_name, layout=layout_name, seed=shown_seed,
                             engine=engine or "auto",
                             specialize=_specialize(specialize, steps * config.agents,
                                                    is_patrol))
        for warning in caught:  # the engine's fallbacks as notes, not Python's warning lines
            click.echo(f"note: {warning.message}", err=True)
    except (PlacementError, patrol.PlacementError) as error:
        click.echo(f"error: {error}", err=True)
        return 1
    except RuntimeFault as error:
        if layout_name is not None:
            click.echo(f"error: {error}", err=True)
            return 1
        click.echo(f"error: {error}; `hitab run` runs agent HFAs without parameters", err=True)
        return 2
    if sim.fallback:
        click.echo(f"note: running on the reference interpreter: {sim.fallback}", err=True)
    world = sim.worlds[0]

    animate = suffix in (".gif", ".mp4")
    # Robots under a controller are labelled by what they were directed to run (Attack, ...).
    directed = is_patrol and layout_name is not None and bool(lib.layouts[layout_name].levels[:-1])
    label = "hfa" if directed else "state"
    frames = []
    if animate:
        from hitab_dsl.viz.world_plot import snapshot, snapshot_patrol

        first = [name.split(".")[-1] for name in sim.labels(0, label)]
        frames.append(snapshot_patrol(world, first) if is_patrol else snapshot(world, first))
    tenth = max(1, steps // 10)
    counted = "captured" if is_patrol else "collected"
    try:
        for tick in range(1, steps + 1):
            sim.step()
            if animate and tick % every == 0:
                labels = sim.labels(0, label)
                frames.append(snapshot_patrol(world, labels) if is_patrol
                              else snapshot(world, labels))
            if tick % tenth == 0 or tick == steps:
                click.echo(f"step {tick}/{steps} ({100 * tick // steps}%): "
                           f"{getattr(world, counted)} {counted}", err=True)
    except (RuntimeFault, UnknownPrimitive, patrol.PlacementError) as error:
        click.echo(f"error at tick {sim.tick}: {error}", err=True)
        return 1

    what = f"layout {layout_name}" if layout_name else f"HFA {hfa_name}"
    if is_patrol:
        _patrol_metric(world, steps, what, shown_seed)
    else:
        history = world.collected_over_time()
        click.echo(f"collected: {world.collected} box(es) in {steps} steps "
                   f"({config.name}, {config.agents} agents, {what}, seed {shown_seed})")
        click.echo("collected over time: " + ", ".join(f"{t}:{int(history[t - 1])}"
                                                       for t in metric_ticks(steps)))
        note = short_run_note(steps, config.experiment.steps)
        if note:
            click.echo(note, err=True)

    if render_path:
        from hitab_dsl.viz.world_plot import (FFmpegMissing, animate_forage, draw_forage,
                                              draw_patrol)

        try:
            if animate:
                animate_forage(frames, render_path, rays=rays,
                               progress=encoding_progress(render_path, len(frames)))
                click.echo(f"wrote {render_path} ({len(frames)} frames)", err=True)
            else:
                import io

                from hitab_dsl.cli.common import atomic_write

                labels = sim.labels(0, label) if sim.tick else None
                if is_patrol:
                    figure = draw_patrol(world, states=labels, sonar=rays, camera=rays)
                else:
                    figure = draw_forage(world, states=labels, rays=rays)
                buffer = io.BytesIO()
                figure.savefig(buffer, format="png", dpi=100)
                atomic_write(render_path, buffer.getvalue())
                click.echo(f"wrote {render_path}", err=True)
        except (FFmpegMissing, OSError) as error:
            click.echo(f"error: cannot write {render_path}: {error}", err=True)
            return 1
    return 0


def short_run_note(steps: int, experiment_steps: int) -> str | None:
    """What a forage run much shorter than the experiment's shows, and where the results are."""
    if steps * 10 > experiment_steps:
        return None
    return (f"note: {steps:,} steps show the HFAs at work, not the paper's results: boxes come "
            "in slowly at first (an agent must find a box, enough agents must gather to pull "
            "it, then haul it to the deposit), so a short run may collect none or one. The "
            f"paper's figures are 100 runs of {experiment_steps:,} steps per treatment; "
            "benchmarks/forage_layouts.py compares the hierarchies over 6,000 steps (docs/"
            "worlds.md, \"What a run shows\").")


def _refuse_render_target(render_path: str, lib, config_path: str) -> int:  # type: ignore[no-untyped-def]
    """1 (with the message) when ``--render`` would replace a file it must not (a .hfa
    file, a trace, a non-picture file of the library or beside the config); checked before
    the run, not after it."""
    from hitab_dsl.atomic import WriteError
    from hitab_dsl.outputs import OutputKind, check_output

    try:
        check_output(render_path, OutputKind.by_signature("picture or animation", RENDER_FORMATS),
                     reading=[*lib.files, config_path])
    except WriteError as error:
        click.echo(f"error: {error}", err=True)
        return 1
    return 0


def encoding_progress(path: str, total: int):  # type: ignore[no-untyped-def]
    """A progress callback for encoding an animation: a line every 10% of the frames (the
    drawing and encoding of a long run take tens of seconds)."""
    tenth = max(1, total // 10)
    click.echo(f"encoding {path}: {total} frames", err=True)

    def report(frame: int, frames: int) -> None:
        done = frame + 1
        if done == frames:  # the file is written after the last frame, all at once
            click.echo(f"  frame {done}/{frames} (100%); writing {path} ...", err=True)
        elif done % tenth == 0:
            click.echo(f"  frame {done}/{frames} ({100 * done // frames}%)", err=True)

    return report


def _patrol_metric(world, steps: int, what: str, seed: int) -> None:
    """The patrol world's metric: captures, each one's time to capture, the boss's visits."""
    config = world.config
    click.echo(f"captured: {world.captured} intruder(s) of {len(world.captures)} that appeared, "
               f"in {steps} steps ({config.name}, {config.robots} robots, {what}, seed {seed})")
    times = world.times_to_capture()
    click.echo("time to capture: " + (", ".join(f"{int(t)} ticks ({t * config.dt:.1f} s)"
                                                for t in times) if len(times) else "none"))
    if world.boss_visits:
        click.echo("boss: " + ", ".join(f"in at {entered}, out at "
                                        f"{left if left is not None else 'still in'}"
                                        for entered, left in world.boss_visits))
    history = world.captured_over_time()
    click.echo("captured over time: " + ", ".join(f"{t}:{int(history[t - 1])}"
                                                  for t in metric_ticks(steps)))
