"""Sampled-data control: the digital blocks every Ts, the continuous blocks in between.

- :mod:`~pmctl.sim.sampled.simulate`: :func:`simulate_sampled`, one run, and the
  position sensor a controller reads;
- :mod:`~pmctl.sim.sampled.fast`: the fast engine, which integrates only the
  continuous blocks between samples (compiled where it can be);
- :mod:`~pmctl.sim.sampled.batch`: N members at once
  (:func:`simulate_sampled_batch`);
- :mod:`~pmctl.sim.sampled.supervised`: the generated code's fault handling in
  Python (``simulate_sampled(..., safety=True)``).

Any digital part can run in the loop: the Python blocks by default, or compiled
code (software in the loop, ``digital=`` a :class:`pmctl.codegen.CompiledController`).
"""

from .batch import SAMPLED_BATCH_DEFAULTS, simulate_sampled_batch
from .simulate import (
    SAMPLED_ENGINES,
    FaultySensor,
    PositionSensor,
    faulty_sensor,
    position_sensor,
    simulate_sampled,
)

__all__ = [
    "SAMPLED_BATCH_DEFAULTS",
    "SAMPLED_ENGINES",
    "FaultySensor",
    "PositionSensor",
    "faulty_sensor",
    "position_sensor",
    "simulate_sampled",
    "simulate_sampled_batch",
]
