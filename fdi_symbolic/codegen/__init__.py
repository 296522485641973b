"""Code generation: C (through CasADi's CodeGenerator) and standalone Python residual filters.

The package, one concept per module (each may import only those before it, and the generic layers below codegen):

* :mod:`~fdi_symbolic.codegen.precision` — single or double precision, the realization form (direct, delta,
  compensated), binary32 literals;
* :mod:`~fdi_symbolic.codegen.names` — safe identifiers, keyword and macro tables, number literals;
* :mod:`~fdi_symbolic.codegen.structure` — the input checks and what every emitter reads from a filter
  (runtime-parameter coefficients, stability factors, the pole rule);
* :mod:`~fdi_symbolic.codegen.c` — the C source and header, and :func:`tidy_casadi` (the one rewriter of CasADi's C);
* :mod:`~fdi_symbolic.codegen.python` — the standalone Python module;
* :mod:`~fdi_symbolic.codegen.thresholds` — the generated robust thresholds (noise + model-error bound);
* :mod:`~fdi_symbolic.codegen.sequential` — the generated sequential test (CUSUM statistics and decisions, with the
  model-error bound as its dead zone);
* :mod:`~fdi_symbolic.codegen.compiled` — the private compile cache and :class:`CompiledFilter`;
* :mod:`~fdi_symbolic.codegen.accuracy` — the measured cost of single precision on long records (imported on use,
  not by this package);
* :mod:`~fdi_symbolic.codegen.generate` — :func:`generated_files`, :func:`emit`, the manifest, and a model file's
  code (:func:`~fdi_symbolic.codegen.generate.codegen_filter`, ``model_code_files``, ``write_model_code``: what
  ``fdi-symbolic codegen`` runs; it measures the accuracy through ``accuracy``, imported on use).

:func:`emit` writes, into ``outdir``:

* ``<name>.c`` — the CasADi-generated step function plus a small wrapper:
  ``<name>_reset``, ``<name>_step`` and the batch loop ``<name>_run`` (C99, no heap, no mutable globals),
* ``<name>.h`` — the hand-readable header (sizes, parameter struct, functions),
* ``<name>.py`` — a standalone module (standard library only; numpy arrays are accepted and returned),
* ``<name>.manifest.json`` — model, parameters, Ts, method, residual equations, signature, content hashes.

Each file is written to a hidden temporary file in ``outdir`` and renamed over its target only when all of them
are complete (:func:`fdi_symbolic.files.write_files`): a failure leaves the previous output untouched and never a
half-written file, and any other file in ``outdir`` is left alone.

Examples
--------
>>> import tempfile, pathlib
>>> from fdi_symbolic import TransferMatrixModel, design_structured_residuals, realize
>>> from fdi_symbolic.codegen import emit
>>> m = TransferMatrixModel.from_file("models/servo.toml")
>>> filt = realize(design_structured_residuals(m, normalize="paper"), params=m.nominal, Ts=0.001)
>>> out = pathlib.Path(tempfile.mkdtemp()) / "servo"
>>> sorted(p.name for p in emit(filt, out, "servo"))
['servo.c', 'servo.h', 'servo.manifest.json', 'servo.py']
"""

from __future__ import annotations

from .c import c_header, c_source, tidy_casadi
from .compiled import CompiledFilter, compile_cached, compile_filter
from .generate import LANGS, emit, generated_files
from .names import safe_name
from .python import python_source
from .structure import pole_rule

__all__ = ["emit", "generated_files", "c_source", "c_header", "python_source", "safe_name", "pole_rule", "LANGS",
           "CompiledFilter", "compile_filter", "tidy_casadi", "compile_cached"]
