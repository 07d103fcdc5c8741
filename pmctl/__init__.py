"""pmctl: the pneumatic-muscle loop of the PBC/NDO paper as python-control blocks.

Blocks (each a ``control.NonlinearIOSystem``): :func:`muscle_plant`,
:func:`friction`, :func:`reference`, :func:`pbc_controller`, :func:`ndo`,
:func:`pid_controller`, :func:`smc_controller`, :func:`adrc_controller`,
:func:`tracking_error`. Composition:
:func:`closed_loop`, :func:`paper_loop`. Running: :func:`simulate`, :func:`metrics`.
Drawing: :func:`plot_block_diagram`. Figures of the paper: :mod:`pmctl.figures`.
Coefficients: :data:`TABLE1`. All quantities in SI units.
"""

from .adrc import adrc_controller
from .coefficient_files import CoefficientSet, load_coefficients, save_coefficients
from .coefficients import (
    COEFFICIENT_KEYS,
    COEFFICIENT_UNITS,
    TABLE1,
    TABLE1_PRINTED,
    resolve_coefficients,
    spring_breakpoint,
)
from .diagram import block_edges, plot_block_diagram
from .friction import friction
from .friction_models import lugre_friction, stribeck_friction
from .loops import CONTROLLERS, closed_loop, controller_blocks, tracking_error
from .metrics import METRIC_UNITS, metrics
from .observer import ndo
from .pbc import pbc_controller
from .pid import pid_controller
from .plant import muscle_plant
from .reference import reference
from .scenarios import paper_loop
from .simulate import SOLVER_DEFAULTS, SimulationError, rest_state, signal, simulate
from .smc import smc_controller
from .valve import pressure_valve

__version__ = "0.1.0"

__all__ = [
    "COEFFICIENT_KEYS",
    "COEFFICIENT_UNITS",
    "CONTROLLERS",
    "METRIC_UNITS",
    "SOLVER_DEFAULTS",
    "TABLE1",
    "TABLE1_PRINTED",
    "CoefficientSet",
    "SimulationError",
    "adrc_controller",
    "block_edges",
    "closed_loop",
    "controller_blocks",
    "friction",
    "load_coefficients",
    "lugre_friction",
    "metrics",
    "muscle_plant",
    "ndo",
    "paper_loop",
    "pbc_controller",
    "pid_controller",
    "plot_block_diagram",
    "pressure_valve",
    "reference",
    "resolve_coefficients",
    "rest_state",
    "save_coefficients",
    "signal",
    "simulate",
    "smc_controller",
    "spring_breakpoint",
    "stribeck_friction",
    "tracking_error",
]
