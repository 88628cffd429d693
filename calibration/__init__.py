"""Calibration of concentric-tube robot models to measured shapes (paper Section 5).

Layer: above ``solver`` (numpy, scipy) and ``models`` (MuJoCo, only for
:class:`calibration.mujoco_source.MujocoSource`, imported on use). Modules:

* :mod:`calibration.measurements`: measured points, file formats (JSON, CSV; units required);
* :mod:`calibration.registration`: rigid point-set registration (Arun et al. 1987);
* :mod:`calibration.parameters`: the dimensionless stiffness parameters (eq. 48) and bounds;
* :mod:`calibration.fit`: :func:`calibrate` (bounded least squares of the camera-frame points,
  stiffness parameters and the base frame), :func:`predict`;
* :mod:`calibration.synthetic`: synthetic experiments with known truth from a points source
  (:class:`SolverSource`; :class:`calibration.mujoco_source.MujocoSource`);
* :mod:`calibration.tables`: the markdown Tables 3-5 and a report.
"""

from .fit import (
    CalibrationResult,
    ErrorStats,
    FittedParameter,
    Prediction,
    calibrate,
    calibrate_models,
    predict,
    state_points,
)
from .measurements import (
    MeasuredPoint,
    Measurement,
    MeasurementError,
    MeasurementSet,
    PointSpec,
    RegistrationPoints,
    check_measurements,
    load_measurements,
    measurement_set,
    parse_measurements,
    parse_point,
    save_measurements,
)
from .parameters import (
    MODELS,
    PAPER_FRAME_CHANGE,
    PAPER_INPUT_ANGLES_DEG,
    PAPER_TABLE3,
    PAPER_TABLE4,
    PAPER_TABLE5,
    CalibrationError,
    ParameterBounds,
    StiffnessParameters,
    expected_bounds,
    paper_bounds,
    parameter_descriptions,
    parameter_names,
)
from .registration import RegistrationError, RigidTransform, register_points
from .synthetic import (
    PointsSource,
    SolverSource,
    SyntheticExperiment,
    noise_sigma_for_worst_case,
    paper_configs,
    synthetic_experiment,
    truth_from_metadata,
)
from .tables import error_table, frame_table, parameter_table, report_markdown

__all__ = [
    "MODELS", "PAPER_INPUT_ANGLES_DEG", "PAPER_TABLE3", "PAPER_TABLE4", "PAPER_TABLE5",
    "PAPER_FRAME_CHANGE", "CalibrationError", "StiffnessParameters", "ParameterBounds",
    "paper_bounds", "expected_bounds", "parameter_names", "parameter_descriptions",
    "FittedParameter", "ErrorStats", "CalibrationResult", "Prediction", "predict", "calibrate",
    "calibrate_models", "state_points", "PointsSource", "SolverSource", "SyntheticExperiment",
    "paper_configs", "noise_sigma_for_worst_case", "synthetic_experiment", "truth_from_metadata",
    "parameter_table", "error_table", "frame_table", "report_markdown",
    "MeasurementError", "PointSpec", "MeasuredPoint", "Measurement", "RegistrationPoints",
    "MeasurementSet", "parse_point", "load_measurements", "parse_measurements",
    "save_measurements", "check_measurements", "measurement_set",
    "RegistrationError", "RigidTransform", "register_points",
]
