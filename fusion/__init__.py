"""locbench's fusion core: the shared differential-drive model, measurement
models, types, the estimator interface, the paper's EKF and frame alignment.

Depends on numpy, scipy and numba only (no gtsam, no ROS).
"""

from .config import EstimatorSettings, RobotConfig, SourceConfig, Transform2D
from .errors import ConfigError, EstimatorError, LocbenchError, LogError
from .measurements import (
    MEASUREMENT_KINDS,
    EncoderModel,
    GnssModel,
    GyroModel,
    MeasurementModel,
    PoseModel,
)
from .model import DiffDriveModel, ProcessNoise, RobotGeometry
from .state import (
    CALIBRATION,
    CALIBRATION_GROUPS,
    POSE,
    STATE_DIM,
    STATE_NAMES,
    STATE_UNITS,
    WHEEL_SPEEDS,
    S,
    StateLayout,
)
from .types import Estimate, Estimator, Innovation, Measurement

__all__ = [
    "CALIBRATION",
    "CALIBRATION_GROUPS",
    "MEASUREMENT_KINDS",
    "POSE",
    "STATE_DIM",
    "STATE_NAMES",
    "STATE_UNITS",
    "WHEEL_SPEEDS",
    "ConfigError",
    "DiffDriveModel",
    "EncoderModel",
    "Estimate",
    "Estimator",
    "EstimatorError",
    "EstimatorSettings",
    "GnssModel",
    "GyroModel",
    "Innovation",
    "LocbenchError",
    "LogError",
    "Measurement",
    "MeasurementModel",
    "PoseModel",
    "ProcessNoise",
    "RobotConfig",
    "RobotGeometry",
    "S",
    "SourceConfig",
    "StateLayout",
    "Transform2D",
]
