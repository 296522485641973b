"""What users install: the wheel and the sdist built from this checkout, the wheel installed non-editable into a
fresh virtual environment, and the command-line tool run from an empty folder (so nothing of the checkout can be
imported or read: the model files come from the installed package).

The environment installs the dependencies from PyPI (pip's cache makes a second run quick), as ``make test``
itself does; the test is skipped, with the reason, only when no C compiler is found for the codegen step.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, timeout: float = 900, env: dict | None = None) -> str:
    out = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    what = " ".join(map(str, cmd))
    assert out.returncode == 0, f"{what} failed ({out.returncode}):\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out.stdout


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    """``python -m build`` (no build isolation: setuptools from the test environment) into a fresh folder."""
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--no-isolation", "--sdist", "--wheel", "--outdir", str(out), str(ROOT)],
         cwd=out)
    return out


def test_the_wheel_holds_every_subpackage_and_the_model_files(dist):
    """Every package of the source tree (found by walking it, not from a list) and every bundled model file are in
    the wheel; ``twine check`` accepts the wheel and the sdist (metadata, README rendering)."""
    wheel = next(dist.glob("*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = sorted(str(p.parent.relative_to(ROOT)) for p in (ROOT / "fdi_symbolic").rglob("__init__.py"))
    assert "fdi_symbolic/codegen" in packages and "fdi_symbolic/servo" in packages
    for pkg in packages:
        assert f"{pkg}/__init__.py" in names, f"{pkg} is missing from the wheel"
    modules = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "fdi_symbolic").rglob("*.py"))
    assert [m for m in modules if m not in names] == []
    models = sorted(p.name for p in (ROOT / "fdi_symbolic" / "models").glob("*.toml"))
    assert "servo.toml" in models and "servo_physical.toml" in models
    assert [m for m in models if f"fdi_symbolic/models/{m}" not in names] == []
    _run([sys.executable, "-m", "twine", "check", "--strict", *map(str, dist.iterdir())], cwd=dist)


@pytest.fixture(scope="module")
def installed(dist, tmp_path_factory) -> tuple[Path, dict]:
    """A fresh virtual environment with the wheel installed (not editable) and its dependencies."""
    venv = tmp_path_factory.mktemp("venv") / "env"
    _run([sys.executable, "-m", "venv", str(venv)], cwd=venv.parent)
    py = venv / "bin" / "python"
    wheel = next(dist.glob("*.whl"))
    _run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", str(wheel)], cwd=venv.parent,
         timeout=1500)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return venv, env


def test_the_installed_tool_runs_from_an_empty_folder(installed, tmp_path):
    """From an empty folder: the package imports from the environment (not the checkout), and ``design``,
    ``structures``, ``codegen`` (its C compiled), ``demo --out`` and ``compare --runs 4`` run on the bundled models."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc or gcc) for the codegen step")
    venv, env = installed
    cli = str(venv / "bin" / "fdi-symbolic")
    py = str(venv / "bin" / "python")
    where = _run([py, "-c", "import fdi_symbolic, fdi_symbolic.codegen, fdi_symbolic.servo; print(fdi_symbolic.__file__)"],
                 cwd=tmp_path, env=env).strip()
    assert str(venv) in where and str(ROOT) not in where
    path = lambda name: _run([py, "-c", f"from fdi_symbolic.modelfile import bundled_model; print(bundled_model({name!r}))"],  # noqa: E731
                             cwd=tmp_path, env=env).strip()
    servo, tanks = path("servo"), path("three_tank")
    assert servo.startswith(str(venv))

    out = _run([cli, "design", servo], cwd=tmp_path, env=env)
    assert "fault signature" in out and "isolability: strong" in out
    out = _run([cli, "structures", servo], cwd=tmp_path, env=env)
    assert "achievable signature rows" in out
    _run([cli, "codegen", servo, "--out", "gen"], cwd=tmp_path, env=env)
    c_files = sorted((tmp_path / "gen").glob("*.c"))
    assert c_files and (tmp_path / "gen" / f"{c_files[0].stem}.manifest.json").is_file()
    for c in c_files:
        _run([cc, "-std=c99", "-O2", "-Wall", "-Werror", "-c", str(c), "-o", str(c.with_suffix(".o"))],
             cwd=tmp_path, env=env)
    out = _run([cli, "demo", "--out", "figures"], cwd=tmp_path, env=env, timeout=1500)
    assert list((tmp_path / "figures").glob("*.png"))
    _run([cli, "compare", tanks, "--runs", "4", "--workers", "1", "--out", "cmp"], cwd=tmp_path, env=env,
         timeout=1500)
    assert list((tmp_path / "cmp").iterdir())
    leftovers = {p.name for p in tmp_path.iterdir()} - {"gen", "figures", "cmp"}
    assert leftovers == set(), f"the commands wrote outside their --out folders: {leftovers}"
