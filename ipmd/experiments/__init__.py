"""Experiments: sweep specs run on joblib or Dask (:mod:`ipmd.experiments.sweeps`, whose names this
package exports), the notebook runner behind ``make figures`` (:mod:`ipmd.notebooks`), the
notebooks' figures and tables (:mod:`ipmd.outputs`) and the analysis of runs (:mod:`ipmd.analysis`).
Nothing below this layer imports it."""

from .sweeps import SPEC_KEYS, committed_sweep, expand, load_spec, notebook_sweep, replicate_seed, sweep

__all__ = ["sweep", "load_spec", "expand", "notebook_sweep", "committed_sweep", "replicate_seed", "SPEC_KEYS"]
