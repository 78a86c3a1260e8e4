"""The batched engine: all agents of all runs of one treatment as rows of arrays, one compiled
pass per stack level per tick (in the foraging world, one for every level: fused.py), exactly
the reference interpreter's meaning (docs/engine.md).

``Simulation`` is the one way to run a library in a world on either engine."""

from hitab_dsl.engine.engine import BatchedEngine
from hitab_dsl.engine.simulation import Simulation, run_seeds

__all__ = ["BatchedEngine", "Simulation", "run_seeds"]
