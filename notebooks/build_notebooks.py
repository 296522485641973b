"""Writes the four notebooks (outputs stripped).  Run: python notebooks/build_notebooks.py"""

from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).resolve().parent


def nb(cells):
    book = nbf.v4.new_notebook()
    book.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    book.cells = [nbf.v4.new_markdown_cell(c[3:]) if c.startswith("md:") else nbf.v4.new_code_cell(c) for c in cells]
    return book


NB1 = [
    "md:# 1. Designing structured residuals, step by step\n\nThe paper's single-input two-output model (section V, "
    "eqs. 12-13): one PWM input, two speed sensors with first-order dynamics.",
    "import sympy as sp\nfrom fdi_symbolic import TransferMatrixModel, design_structured_residuals\n\n"
    "m = TransferMatrixModel.from_strings([[\"K1/(T1*s + 1)\"], [\"K2/(T2*s + 1)\"]], inputs=[\"u\"],\n"
    "                                     outputs=[\"y1\", \"y2\"], positive=[\"K1\", \"K2\", \"T1\", \"T2\"])\nm",
    "md:## The primary residual (eq. 4) and the matrix of eq. 16\n\n$r = y - G u$; in vector form "
    "$0 = [1\\;0]^T y_1 + [0\\;1]^T y_2 - G u$: each residual row must annihilate the column of the signal it is "
    "blind to.",
    "y1, y2, u = sp.symbols(\"y1 y2 u\")\nprimary = sp.Matrix([y1, y2]) - m.G * sp.Matrix([u])\nprimary",
    "N16 = sp.Matrix.hstack(sp.eye(2), -m.G)\nN16",
    "md:## Null-space rows (eqs. 18-20) and structured residuals (eqs. 21-23)",
    "d = design_structured_residuals(m, normalize=\"paper\")\nd.W",
    "d",
    "for eq in d.residual_equations():\n    display(eq)",
    "md:## Fault-signature table and isolability (Table 5)",
    "d.signature",
    "print(d.signature.table())\nprint(\"isolability:\", d.signature.isolability(), \"- min distance\", "
    "d.signature.min_distance())\nassert d.signature.isolability() == \"strong\"\nassert d.verify()",
    "md:## A model of your own: three outputs and a disturbance\n\nThe disturbance is always decoupled; the "
    "filter poles are chosen (here at -5) so that every filter is proper and stable.",
    "m3 = TransferMatrixModel.from_strings([[\"2/(s + 1)\"], [\"1/(s + 2)\"], [\"3/(s + 3)\"]],\n"
    "                                      Gd=[[\"1/(s + 1)\"], [\"0\"], [\"1/(s + 4)\"]])\n"
    "d3 = design_structured_residuals(m3, poles=-5)\nassert d3.verify() and all(x == 0 for x in d3.Rd)\nd3",
]

NB2 = [
    "md:# 2. Reproducing the paper's experiments on the simulated servo\n\nExperiment 1 (section VII): encoder + "
    "tachogenerator with the model; a +5 rpm tacho offset at t = 15 s.",
    "%matplotlib inline\nimport matplotlib.pyplot as plt\nfrom IPython.display import Image, display\n"
    "from fdi_symbolic import experiment1, experiment2\nfrom fdi_symbolic.experiments import save_figures, "
    "save_bank_figures\nfrom fdi_symbolic.servo import SensorOffset\n\n"
    "res1 = experiment1([SensorOffset(\"tacho\", 5.0, 15.0)])\nprint(res1.summary())\nres1.extra[\"setup\"].identified",
    "for p in save_figures(res1, \"out\", \"nb_experiment1\"):\n    display(Image(filename=str(p)))",
    "md:Figs. 5-8: the PI loop follows the faulty tachogenerator, so the encoder (true speed) drops by 5 rpm; "
    "r1 and r3 fire and r2 stays silent: the pattern of column f_y2 in Table 5.",
    "assert res1.isolated == \"f_y2\" and res1.false_alarm_count == 0",
    "md:## Experiment 2 (section VIII): the tachogenerator only, with a bank of two models",
    "res2 = experiment2([SensorOffset(\"tacho\", 5.0, 15.0)])\nprint(res2.summary())\n"
    "for p in save_bank_figures(res2, \"out\", \"nb_experiment2\"):\n    display(Image(filename=str(p)))",
    "assert res2.isolated == \"f_y2\"",
    "md:## Discussion\n\nBoth schemes detect the predetermined fault at once and without false alarms. The bank "
    "needs no second sensor, but it can only name the modes it was given: a fault outside the bank is reported "
    "as unknown, an encoder fault is invisible, and a magnetic field on the tachogenerator passes for the "
    "+5 rpm offset. The encoder of experiment 1, working on a different physical principle, keeps telling the "
    "true speed, which is also what a fault-tolerant controller would need.",
]

NB3 = [
    "md:# 3. Hardware versus analytical redundancy: a small campaign\n\nThe same simulated runs seen by three "
    "schemes: hardware+model (exp. 1), model-bank (exp. 2) and triplex-vote (three identical tachos).",
    "from IPython.display import Image, Markdown, display\nfrom fdi_symbolic.evaluate import Scenario, run_campaign\n"
    "from fdi_symbolic.servo import ActuatorGain, MagneticDisturbance, SensorOffset\n\n"
    "scenarios = [Scenario(\"no_fault\"), Scenario(\"tacho_offset_2rpm\", (SensorOffset(\"tacho\", 2.0, 8.0),)),\n"
    "             Scenario(\"tacho_offset_5rpm\", (SensorOffset(\"tacho\", 5.0, 8.0),)),\n"
    "             Scenario(\"tacho_offset_10rpm\", (SensorOffset(\"tacho\", 10.0, 8.0),)),\n"
    "             Scenario(\"actuator_gain_0.8\", (ActuatorGain(0.8, 8.0),)),\n"
    "             Scenario(\"magnetic_5rpm\", (MagneticDisturbance(5.0, 8.0),))]\n"
    "camp = run_campaign(scenarios, runs=12, duration=15.0, workers=1, progress=True)\n"
    "display(Markdown(camp.to_markdown()))",
    "for p in camp.plot(\"out\"):\n    display(Image(filename=str(p)))",
    "md:## The threshold trade-off\n\nScaling all thresholds trades detection against false alarms; the sweep "
    "above reads it from the largest normalized residual of every run before and after the fault onset.",
    "s = camp.summary.set_index([\"scheme\", \"scenario\"])\n"
    "assert s.loc[(\"triplex-vote\", \"magnetic_5rpm\"), \"missed_detection_rate\"] == 1.0\n"
    "assert s.loc[(\"hardware+model\", \"magnetic_5rpm\"), \"isolation_rate\"] == 1.0\n"
    "s[[\"missed_detection_rate\", \"isolation_rate\", \"sensors\"]]",
    "md:## When each scheme is the right buy\n\n* **Encoder + tachogenerator + model** (2 diverse sensors): isolates "
    "sensor and actuator faults and survives common-mode disturbances; the choice when the loop must keep "
    "running on a healthy sensor.\n* **Model bank** (1 sensor): cheapest; right when the faults to expect are few "
    "and known in advance, and a shutdown on 'unknown' is acceptable.\n* **Triplex voting** (3 identical sensors): "
    "no model needed and robust to model error, but blind to actuator faults and to disturbances that hit all "
    "three sensors alike.",
]

NB4 = [
    "md:# 4. Generated code: C and Python residual filters\n\nRealize the paper's residuals at Ts = 1 ms, emit C "
    "and Python, compile the C, and check both against the Python runtime on a simulated record.",
    "import ctypes, subprocess, tempfile\nfrom pathlib import Path\nimport numpy as np\n"
    "from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize\n"
    "from fdi_symbolic.codegen import emit\nfrom fdi_symbolic.runtime import ResidualMonitor\n"
    "from fdi_symbolic.servo import SensorOffset, simulate\n\n"
    "m = TransferMatrixModel.from_file(\"../models/servo.toml\")\n"
    "filt = realize(design_structured_residuals(m, normalize=\"paper\"), params=m.nominal, Ts=0.001)\nfilt",
    "out = Path(tempfile.mkdtemp()) / \"servo\"\nfor p in emit(filt, out, \"servo\"):\n    print(p.name, p.stat().st_size, \"bytes\")\n"
    "print((out / \"servo.h\").read_text()[:900])",
    "subprocess.run([\"cc\", \"-O2\", \"-std=c99\", \"-shared\", \"-fPIC\", str(out / \"servo.c\"), \"-o\", "
    "str(out / \"libservo.so\"), \"-lm\"], check=True)\nlib = ctypes.CDLL(str(out / \"libservo.so\"))\n"
    "P = ctypes.POINTER(ctypes.c_double)\nlib.servo_run.argtypes = [P, P, ctypes.c_long, P, P]\n\n"
    "rec = simulate(duration=20.0, faults=[SensorOffset(\"tacho\", 5.0, 15.0)], seed=1)\nZ = np.ascontiguousarray(rec.z())\n"
    "x = np.zeros(filt.nx); R_c = np.empty((len(Z), filt.nr))\n"
    "lib.servo_run(x.ctypes.data_as(P), Z.ctypes.data_as(P), len(Z), None, R_c.ctypes.data_as(P))\nR_c[-3:]",
    "import importlib.util\nspec = importlib.util.spec_from_file_location(\"servo_gen\", out / \"servo.py\")\n"
    "mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)\nR_py = mod.ResidualFilter().run(Z)\n"
    "R_rt = ResidualMonitor(filt, thresholds=1.0).run(Z).residuals\n"
    "print(\"C vs Python module:\", np.max(np.abs(R_c - R_py)), \" C vs runtime:\", np.max(np.abs(R_c - R_rt)))\n"
    "assert np.allclose(R_c, R_py, rtol=1e-9, atol=1e-6) and np.allclose(R_c, R_rt, rtol=1e-9, atol=1e-6)",
]

for name, cells in (("01_design_walkthrough", NB1), ("02_paper_reproduction", NB2),
                    ("03_hardware_vs_analytical", NB3), ("04_codegen", NB4)):
    nbf.write(nb(cells), HERE / f"{name}.ipynb")
    print("wrote", name)
