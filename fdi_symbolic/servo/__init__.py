"""The paper's test rig, the Inteco modular servo, and everything only it uses.

:mod:`~fdi_symbolic.servo.plant` (physics, the servo's sensor names and faults, its record, the simulators),
:mod:`~fdi_symbolic.servo.identification` (first-order models fitted to a run),
:mod:`~fdi_symbolic.servo.experiments` (the paper's experiments 1 and 2 and the robust variant) and
:mod:`~fdi_symbolic.servo.figures` (their figures).  The package sits above every generic module (it may import
any of them) and below the CLI; no generic module imports it.  This module re-exports the names of the earlier
``fdi_symbolic.servo`` module and the experiments (these, and the figures, imported on first use).

Examples
--------
>>> from fdi_symbolic.servo import simulate, SensorOffset
>>> rec = simulate(duration=2.0, faults=[SensorOffset("tacho", 5.0, 1.0)], seed=1)
>>> rec.t.shape, rec.fault_labels[-1]
((2000,), 'f_y2')
"""

from .._moved import forward
from .identification import IdentifiedModel, identification_run, identify
from .plant import (
    BACKEND,
    BACKENDS,
    DEFAULT_BACKEND,
    FAULT_NAMES,
    FAULT_TYPES,
    RPM_PER_RAD_S,
    SENSOR_ALIASES,
    SENSORS,
    ActuatorGain,
    ActuatorOffset,
    MagneticDisturbance,
    Record,
    SensorDrift,
    SensorDropout,
    SensorGain,
    SensorOffset,
    SensorStuck,
    ServoParams,
    magnetic_field,  # noqa: F401 (the earlier module had it; evaluate uses it)
    simulate,
    simulate_many,
)

__all__ = [
    "ServoParams", "Record", "simulate", "simulate_many", "identify", "identification_run", "IdentifiedModel",
    "SensorOffset", "SensorDrift", "SensorGain", "SensorStuck", "SensorDropout", "ActuatorGain", "ActuatorOffset",
    "MagneticDisturbance", "SENSORS", "SENSOR_ALIASES", "FAULT_NAMES", "FAULT_TYPES", "RPM_PER_RAD_S", "BACKEND",
    "BACKENDS", "DEFAULT_BACKEND", "experiment1", "experiment2",
]

_LAZY = {name: "fdi_symbolic.servo.experiments" for name in (
    "experiment1", "experiment2", "Experiment1Setup", "setup_experiment1", "setup_experiment2", "servo_model",
    "DEFAULT_MODES", "RobustSetup", "setup_robust", "EVALUATIONS", "CALIBRATION_SEEDS", "PHYSICAL_MODEL",
    "PROFILE_RPM")}
_LAZY.update(dict.fromkeys(("save_figures", "save_bank_figures", "save_robust_figure"), "fdi_symbolic.servo.figures"))
# the experiments and figures on first use (they import the monitor and the design); any other name (the simulator's
# private parts, e.g. _c_simulator) from the plant, where the earlier module had it
__getattr__ = forward(__name__, _LAZY, default="fdi_symbolic.servo.plant")
