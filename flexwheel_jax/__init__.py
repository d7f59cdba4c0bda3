"""flexwheel_jax: a differentiable model of a flexible metal wheel on soft lunar soil.

The library never enables float64 on import; call
``jax.config.update("jax_enable_x64", True)`` for the full-accuracy (1e-8) model.
"""

from . import status
from .model import Model
from .params import JLU_M1, REFERENCE_WHEEL, Soil, Wheel, validate_inputs
from .quadrature import DEFAULT_NODES
from .roots import RootInfo, increasing_root
from .soil_mechanics import terzaghi_factors
from .static import StaticState, solve_static, static_sinkage
from .traction import (
    Traction,
    bulldozing_resistance,
    lyasko_sinkage,
    prefetch_traction,
    traction,
    traction_from_static,
    traction_point,
    traction_stored,
    tread_thrust,
)

from .calibrate import CalibrationResult, calibrate
from .sensitivity import MonteCarloSummary, Sensitivity, elasticities, monte_carlo
from .sweep import SingleDeviceWarning, Sweep, sweep
from .measurements import MeasurementError, SingleWheelTests, read_single_wheel_tests
from .validation import ValidationReport, cross_validate, validate
from .vehicle import Condition, Gradeability, OperatingPoint, Vehicle, gradeability, operating_point

__version__ = "0.1.0"


def __getattr__(name: str):
    """`fw.design` is imported on first use: it brings optax and the optimiser (0.2 s), which
    `flexwheel predict` and the model alone do not need."""
    if name == "design":
        import importlib

        return importlib.import_module(".design", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CalibrationResult",
    "Condition",
    "Gradeability",
    "OperatingPoint",
    "Vehicle",
    "gradeability",
    "operating_point",
    "MeasurementError",
    "SingleWheelTests",
    "ValidationReport",
    "cross_validate",
    "read_single_wheel_tests",
    "validate",
    "DEFAULT_NODES",
    "MonteCarloSummary",
    "Sensitivity",
    "SingleDeviceWarning",
    "Sweep",
    "calibrate",
    "design",
    "elasticities",
    "monte_carlo",
    "sweep",
    "JLU_M1",
    "REFERENCE_WHEEL",
    "RootInfo",
    "Model",
    "Soil",
    "StaticState",
    "Traction",
    "Wheel",
    "bulldozing_resistance",
    "increasing_root",
    "lyasko_sinkage",
    "prefetch_traction",
    "solve_static",
    "static_sinkage",
    "status",
    "terzaghi_factors",
    "traction",
    "traction_from_static",
    "traction_point",
    "traction_stored",
    "tread_thrust",
    "validate_inputs",
]
