"""Moved: campaigns for any model live in :mod:`fdi_symbolic.campaign`, the servo's campaign (its schemes, scenarios
and triplex voting) in :mod:`fdi_symbolic.servo.campaign`.  This module forwards the old names."""
from ._moved import forward

_SERVO = "fdi_symbolic.servo.campaign"
__getattr__ = forward(__name__, {name: _SERVO for name in (
    "Scenario", "ServoScenario", "default_scenarios", "robust_scenarios", "run_campaign", "scenario_class", "SCHEMES",
    "SENSORS_PER_SCHEME", "COST_PER_SCHEME", "MAX_DURATION", "SERVO_LABELS", "LOW_SPEED_ONSET", "STEP_RAMP_PROFILE",
    "_check_reference", "_reference_function", "_Profile", "_triplex", "_run_task", "_TRIPLEX_THRESHOLD",
    "_commissioned_sigma", "_warm",
    # the servo's names the old module imported
    "EVALUATIONS", "FAULT_TYPES", "ActuatorGain", "ActuatorOffset", "MagneticDisturbance", "SensorDrift",
    "SensorDropout", "SensorGain", "SensorOffset", "SensorStuck", "ServoParams", "_c_simulator", "magnetic_field",
    "simulate_many", "after_mask")}, default="fdi_symbolic.campaign")
