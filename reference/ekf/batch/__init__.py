"""N independent filters stepped together (:class:`BatchFilter`) and its engines.

- :mod:`~agvloc.reference.ekf.batch.batch_filter`: :class:`BatchFilter`;
- :mod:`~agvloc.reference.ekf.batch.interface`: the engine interface (:class:`Engine`, its typed
  inputs) and what the compiled engines share;
- :mod:`~agvloc.reference.ekf.batch.registry`: the engines by name, and ``backend="auto"``;
- the engines: :mod:`~agvloc.reference.ekf.batch.numpy_engine`,
  :mod:`~agvloc.reference.ekf.batch.numba_engine` (optional numba),
  :mod:`~agvloc.reference.ekf.batch.native_engine` (C++, ``ekf_soa.cpp``, built on first use).

Imports run one way: engines import the model, the state and the interface; the registry
imports the engines (the compiled ones lazily); :class:`BatchFilter` imports the registry.
"""

from agvloc.reference.ekf.batch.batch_filter import BatchFilter
from agvloc.reference.ekf.batch.interface import (
    BatchUpdate,
    Engine,
    PredictInputs,
    StateBuffers,
    UpdateInputs,
)
from agvloc.reference.ekf.batch.numpy_engine import BATCH_CHUNK

__all__ = [
    "BATCH_CHUNK",
    "BatchFilter",
    "BatchUpdate",
    "Engine",
    "PredictInputs",
    "StateBuffers",
    "UpdateInputs",
]
