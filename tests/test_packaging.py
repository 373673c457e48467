"""The wheel holds every module of realm_sim/ and policies/ and the data read at run time (models/, assets/, the
study page), and an unpacked wheel finds its own copy of the data, away from the checkout.

The wheel is built from a copy of the sources, without network or build isolation (the installed setuptools).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "realm_sim", "policies", "models", "assets")
MODULE_ROOTS = ("realm_sim", "policies")
# Checkout folder -> its place in the wheel (pyproject.toml's [tool.setuptools.package-dir]).
DATA = {"models": "realm_sim/_data/models", "assets": "realm_sim/_data/assets",
        "realm_sim/apps/study_page": "realm_sim/apps/study_page"}
REQUIRED = ("models/ameca_head.xml", "models/ameca_head_skin.xml", "models/scene.xml", "models/scene_primitive.xml",
            "models/ameca_channels.yaml", "models/ameca_retarget.yaml", "assets/eyelid_upper.obj",
            "assets/eyelid_upper_rim.obj", "assets/eyelid_lower.obj", "assets/ameca_face.skn", "assets/ameca_face.png",
            "assets/ameca_face_landmarks.json", "assets/example_speech.wav", "assets/realm_robot.pt",
            "realm_sim/apps/study_page/index.html")


def _files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    dist = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                           "--quiet", "-w", str(dist), str(src)], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (built,) = dist.glob("realm_sim-*.whl")
    return built


def test_wheel_holds_every_module_and_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = [p.relative_to(ROOT).as_posix() for root in MODULE_ROOTS for p in _files(ROOT / root)
               if p.suffix == ".py"]
    missing = [m for m in modules if m not in names]
    assert not missing, f"not in the wheel (add the package to pyproject.toml's [tool.setuptools] packages): {missing}"
    data = {f"{DATA[folder]}/{p.relative_to(ROOT / folder).as_posix()}": p.relative_to(ROOT).as_posix()
            for folder in DATA for p in _files(ROOT / folder)}
    assert set(REQUIRED) <= set(data.values())
    missing = [checkout for wheel_name, checkout in data.items() if wheel_name not in names]
    assert not missing, f"not in the wheel (see pyproject.toml's [tool.setuptools.package-data]): {missing}"
    entry_points = zipfile.ZipFile(wheel).read("realm_sim-0.1.0.dist-info/entry_points.txt").decode()
    assert "realm-sim = realm_sim.cli:main" in entry_points


def test_unpacked_wheel_reads_its_own_models_and_assets(wheel, tmp_path):
    """constants resolves to the wheel's realm_sim/_data, where the MJCF's ../assets paths hold: both faces load."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    script = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "import mujoco\n"
        "from realm_sim import constants\n"
        "assert constants.PACKAGE_DIR == constants.MODELS_DIR.parents[1] == constants.ASSETS_DIR.parents[1], "
        "(constants.PACKAGE_DIR, constants.MODELS_DIR)\n"
        "assert str(constants.MODELS_DIR).startswith(sys.argv[1]), constants.MODELS_DIR\n"
        "for scene in constants.FACE_SCENES.values():\n"
        "    mujoco.MjModel.from_xml_path(str(scene))\n"
        "for path in (constants.CHANNEL_SPEC, constants.RETARGET_RULES, constants.FACE_LANDMARKS):\n"
        "    assert path.is_file(), path\n"
    )
    proc = subprocess.run([sys.executable, "-c", script, str(site)], cwd=tmp_path, capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 0, proc.stderr
