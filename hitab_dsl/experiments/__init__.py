"""The paper's experiments: experiment files (spec), runs on Dask stored as Parquet (run,
store), and the paper's figures and statistics (report). docs/experiments.md."""

from hitab_dsl.experiments.spec import Experiment, load_experiment

__all__ = ["Experiment", "load_experiment"]
