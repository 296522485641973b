"""The end-to-end demonstration on the paper's servo (what ``fdi-symbolic demo`` runs): the structured residuals of
the servo's model, experiment 1 with three faults, experiment 2 (the bank of two models) and the robust evaluation
on a rig 10 % off, with their figures.

Owns the demonstration's sequence and what it says; the experiments are :mod:`fdi_symbolic.servo.experiments`, the
figures :mod:`fdi_symbolic.servo.figures`.  May import the generic modules and the servo modules before it.

Examples
--------
>>> SERVO_MODEL.name
'servo.toml'
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..design import design_structured_residuals
from ..errors import FDIError
from ..files import writable_dir
from ..injection import ActuatorGain
from ..model import TransferMatrixModel
from ..modelfile import bundled_model
from .experiments import experiment1, experiment2
from .figures import save_bank_figures, save_figures, save_robust_figure
from .plant import SensorOffset, ServoParams

__all__ = ["SERVO_MODEL", "run_demo"]

#: the paper's servo model, the only model the demonstration runs on (it simulates the servo rig)
SERVO_MODEL = bundled_model("servo")


def run_demo(model: str | os.PathLike = SERVO_MODEL, out: str | os.PathLike = "out", *, seed: int = 0,
             write: Callable[[str], object] = print) -> bool:
    """Run the demonstration, writing its report line by line through *write* and its figures into *out*; True when
    every fault is isolated as the signature predicts.

    Parameters
    ----------
    model : str or path
        The servo's model file (another model is refused: the experiments identify, simulate and monitor the
        paper's servo rig, so another model's design printed above servo results would be a wrong answer).
    out : str or path
        The folder of the figures (created).
    seed : int
        The noise seed of the scenario runs.
    write : callable
        Takes each line of the report (default :func:`print`).

    Returns
    -------
    bool

    Raises
    ------
    FDIError
        *model* is not the servo's model; *out* cannot be written.

    Examples
    --------
    >>> try:
    ...     run_demo("models/three_tank.toml", write=lambda line: None)
    ... except FDIError as exc:
    ...     print(str(exc).split(";")[0])
    demo runs the paper's experiments on the simulated servo and needs its model (models/servo.toml)
    """
    m = TransferMatrixModel.from_file(model)
    servo = TransferMatrixModel.from_file(SERVO_MODEL)
    if (m.G, m.outputs, m.inputs) != (servo.G, servo.outputs, servo.inputs) or m.nominal != servo.nominal:
        raise FDIError(f"demo runs the paper's experiments on the simulated servo and needs its model "
                       f"(models/servo.toml); {str(model)!r} is model {m.name!r}: use `fdi-symbolic design`, "
                       "`structures` and `codegen` on it, or fdi_symbolic.campaign.run_model_campaign from Python")
    writable_dir(out, "--out folder")
    write("Paper section V: structured residuals of the servo model (eqs. 18-23, Table 5)\n")
    design = design_structured_residuals(m, **m.design_options())
    write(str(design))
    design.verify()
    write("exact decoupling verified: Q [G; I] = 0 and blind entries of Rf are zero\n")
    write("Paper section VII, experiment 1 on the simulated servo (30 rpm, fault at t = 15 s)")
    res = experiment1([SensorOffset("tacho", 5.0, 15.0)], duration=30.0, seed=seed)
    setup = res.extra["setup"]
    idm = setup.identified
    write(f"  identified: K1 = {idm.K1:.1f}, T1 = {idm.T1:.3f} s (encoder), K2 = {idm.K2:.1f}, T2 = {idm.T2:.3f} s "
          f"(tacho), friction PWM u0 = {idm.u0:.5f}")
    write(f"  filter: {setup.filter!r}")
    write(f"  thresholds: {', '.join(f'{v:.3g}' for v in setup.thresholds)}")
    out = Path(out)
    paths = save_figures(res, out, "experiment1_tacho_offset")
    fired = [n for n, f in zip(res.residual_names, res.flags[-1]) if f]
    write(f"  tacho +5 rpm offset: {res.summary()}; residuals firing at the end: {', '.join(fired) or 'none'}")
    ok = res.isolated == "f_y2" and fired == ["r1", "r3"]
    for label, faults, expect in (("encoder +5 rpm offset", [SensorOffset("encoder", 5.0, 15.0)], "f_y1"),
                                  ("actuator gain 0.8", [ActuatorGain(0.8, 15.0)], "f_u")):
        r = experiment1(faults, duration=30.0, seed=seed)
        paths += save_figures(r, out, "experiment1_" + label.split()[0])
        write(f"  {label}: {r.summary()}")
        ok = ok and r.isolated == expect
    ok = _bank(seed, out, paths, write) and ok
    ok = _adaptive(seed, out, paths, write) and ok
    write(f"figures: {len(paths)} files in {out}/")
    write("all faults isolated as the signature predicts" if ok else "ISOLATION MISMATCH")
    return ok


def _bank(seed: int, out: Path, paths: list, write: Callable[[str], object]) -> bool:
    """Paper section VII, experiment 2: the tachogenerator alone with a bank of two models (Figs. 10-12)."""
    write("\nPaper section VII, experiment 2: tachogenerator only, a bank of two models (nominal, tacho +5 rpm)")
    res = experiment2([SensorOffset("tacho", 5.0, 15.0)], duration=30.0, seed=seed)
    paths += save_bank_figures(res, out, "experiment2_tacho_offset")
    write(f"  tacho +5 rpm offset: {res.summary()}")
    return res.isolated == "f_y2"


def _adaptive(seed: int, out: Path, paths: list, write: Callable[[str], object]) -> bool:
    """The physical model with declared uncertainty on a rig 10 % off, moving reference: adaptive thresholds."""
    p = ServoParams()
    plant = dataclasses.replace(p, J=p.J * 1.1, b=p.b * 0.9, k=p.k * 1.08)

    def reference(t):
        t = np.asarray(t)
        return 20.0 + 20.0 * (t > 8) - 10.0 * (t > 12)

    write("\nRobust evaluation (models/servo_physical.toml: J, b, k +-10 %, tacho gain +-1 %), on a rig with J +10 %, "
          "b -10 %, k +8 %,\nreference 20 -> 40 -> 30 rpm:")
    fixed = experiment1(duration=30.0, seed=seed, plant=plant, reference=reference)
    free = experiment1(duration=30.0, seed=seed, plant=plant, reference=reference, evaluation="adaptive")
    quiet = experiment1(duration=30.0, seed=seed, plant=plant, reference=reference, evaluation="cusum")
    write(f"  fault-free, paper's fixed thresholds: {fixed.false_alarm_count} false alarms; adaptive thresholds: "
          f"{free.false_alarm_count}; sequential (CUSUM, 10 h between false alarms per residual): "
          f"{quiet.false_alarm_count}")
    ok = free.false_alarm_count == 0 and quiet.false_alarm_count == 0
    for evaluation in ("adaptive", "cusum"):
        for size in (10.0, 5.0):
            res = experiment1([SensorOffset("tacho", size, 18.0)], duration=30.0, seed=seed, plant=plant,
                              reference=reference, evaluation=evaluation)
            seen = sorted(set(res.decisions[res.t >= 18.0].astype(str)) - {"no fault"})
            write(f"  tacho +{size:g} rpm at 18 s, {evaluation}: {res.summary()}; decisions after the onset: "
                  f"{', '.join(seen)}")
            ok = ok and res.false_alarm_count == 0 and not ({"f_y1", "f_u"} & set(seen))
            if size == 10.0:
                est = res.fault_estimate
                ok = ok and res.isolated == "f_y2" and (evaluation != "cusum" or (est is not None and
                                                                                   est.low <= size <= est.high))
                paths.append(save_robust_figure(res, out, f"experiment1_{evaluation}_tacho10"))
    write("  (J(t) provably covers every plant in the declared box that behaves as its Tustin discretization, the "
          "paper's assumption;\n  the simulated rig holds its PWM between samples, and ModelErrorBound(plant='zoh') "
          "that covers it too raises J at steady state\n  from about 5 to 12.5 rpm here, from the worst case of the "
          "controller's sample-to-sample PWM noise; a 5 rpm tacho offset\n  is at times inside the model error of r1, "
          "so only r3, which compares the sensors, is sure of it, and the answer is then\n  'one of the two "
          "sensors')")
    return ok
