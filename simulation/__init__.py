"""Simulation: making data, evaluating detectors on it, and the chapter-8 experiment.

Three subpackages, one per role:

- :mod:`agvloc.simulation.data` -- what makes data: the pyrender/OSMesa marker renderer
  (``render``), the golden-set generator (``golden``; the sets are read by
  :mod:`agvloc.fixtures.golden_sets`), the chapter-8 scenarios (``scenario``) and the vehicle's
  trajectories and IMU readings (``trajectory``);
- :mod:`agvloc.simulation.detection` -- the detector metrics of chapter 4 on the golden sets
  (``metrics``), the reference side by side with the peers of :mod:`peers`;
- :mod:`agvloc.simulation.chapter8` -- the experiment of chapter 8: the indoor and outdoor runs
  (``indoor``, ``outdoor``), their reproduction next to Tables 8.1-8.12 (``reproduce``)
  and its scoring against the thesis (``discrepancies``).
"""
