"""The batched engine: all agents of all runs of one treatment as rows of arrays, one compiled
pass per tick, exactly the reference interpreter's meaning (docs/engine.md)."""

from hitab_dsl.engine.engine import BatchedEngine

__all__ = ["BatchedEngine"]
