"""The package installs as a wheel, not only editable: every subpackage and data file."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("control", "drivers", "sim_backend", "daemon")


def _subpackages() -> list[str]:
    names = []
    for pkg in PACKAGES:
        for init in sorted((ROOT / pkg).rglob("__init__.py")):
            rel = init.parent.relative_to(ROOT)
            names.append(".".join(["foveate", *rel.parts]))
    return names


@pytest.mark.slow
def test_wheel_installs_and_runs(tmp_path: Path) -> None:
    # Build from a copy, so that setuptools' build/ folder stays out of the checkout.
    src = tmp_path / "src"
    for name in (*PACKAGES, "config"):
        shutil.copytree(ROOT / name, src / name, symlinks=True)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    dist = tmp_path / "dist"
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
         "-w", str(dist), str(src)],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = dist.glob("foveate-*.whl")
    env_dir = tmp_path / "venv"
    # The dependencies come from this interpreter's site-packages; foveate from the wheel.
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    inst = subprocess.run(
        [str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--target",
         str(tmp_path / "site"), str(wheel)],
        capture_output=True, text=True, cwd=tmp_path, env=env,
    )  # fmt: skip
    assert inst.returncode == 0, inst.stdout + inst.stderr
    site = tmp_path / "site"
    env["PYTHONPATH"] = str(site)
    mods = _subpackages()
    code = (
        "import importlib, sys\n"
        f"site = {str(site)!r}\n"
        f"for name in {mods!r}:\n"
        "    m = importlib.import_module(name)\n"
        "    assert m.__file__ and m.__file__.startswith(site), (name, m.__file__)\n"
        "from importlib import resources\n"
        "for pkg, f in [('foveate.daemon.config', 'default.toml'),\n"
        "               ('foveate.daemon.io', 'status.schema.json'),\n"
        "               ('foveate.daemon.dashboard', 'static/index.html'),\n"
        "               ('foveate.daemon.dashboard', 'static/app.js'),\n"
        "               ('foveate.daemon.dashboard', 'static/plots.js'),\n"
        "               ('foveate.daemon.dashboard', 'static/style.css')]:\n"
        "    assert resources.files(pkg).joinpath(f).read_text().strip(), (pkg, f)\n"
        "from foveate.daemon.config.schema import load_default\n"
        "load_default()\n"
        "print('ok', len(sys.argv))\n"
    )
    # -S: no site-packages .pth files, so the editable install of this checkout cannot
    # shadow the wheel; the dependencies are put back on the path explicitly.
    deps = subprocess.run(
        [sys.executable, "-c", "import numpy, os; print(os.path.dirname(os.path.dirname("
         "numpy.__file__)))"], capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip
    env["PYTHONPATH"] = os.pathsep.join([str(site), deps])
    run = subprocess.run(
        [str(py), "-S", "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env
    )
    assert run.returncode == 0 and "ok" in run.stdout, run.stdout + run.stderr
    scripts = tmp_path / "site" / "bin"
    cli = subprocess.run(
        [str(scripts / "foveate"), "--help"], capture_output=True, text=True, cwd=tmp_path, env=env
    )
    assert cli.returncode == 0, cli.stdout + cli.stderr
    for command in ("run", "sim", "cmd", "bench", "monitor", "scan", "figures", "sim-bus"):
        assert command in cli.stdout
