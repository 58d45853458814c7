"""N independent filters stepped together (:class:`BatchFilter`) and its engines.

- :mod:`~reference.ekf.batch.batch_filter`: :class:`BatchFilter`;
- :mod:`~reference.ekf.batch.interface`: the engine interface (:class:`Engine`, its typed
  inputs) and what the compiled engines share;
- :mod:`~reference.ekf.batch.registry`: the engines by name, and ``backend="auto"``;
- the engines: :mod:`~reference.ekf.batch.numpy_engine`,
  :mod:`~reference.ekf.batch.numba_engine` (optional numba),
  :mod:`~reference.ekf.batch.native_engine` (C++, ``ekf_soa.cpp``, built on first use).

Imports run one way: engines import the model, the state and the interface; the registry
imports the engines (the compiled ones lazily); :class:`BatchFilter` imports the registry.
"""

from reference.ekf.batch.batch_filter import BatchFilter
from reference.ekf.batch.interface import (
    BatchUpdate,
    Engine,
    PredictInputs,
    StateBuffers,
    UpdateInputs,
)
from reference.ekf.batch.numpy_engine import BATCH_CHUNK

__all__ = [
    "BATCH_CHUNK",
    "BatchFilter",
    "BatchUpdate",
    "Engine",
    "PredictInputs",
    "StateBuffers",
    "UpdateInputs",
]
