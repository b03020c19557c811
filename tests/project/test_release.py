"""One source of the version, a changelog entry for it, and the package metadata and data a
release needs (the wheel itself is built and installed by .ci/wheel_smoke.sh)."""

import importlib.metadata
import re

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib
from pathlib import Path

import formation_env

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_version_has_one_source():
    project = PYPROJECT["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "formation_env.__version__"}
    assert re.fullmatch(r"\d+\.\d+\.\d+", formation_env.__version__)
    # The installed metadata agrees (an editable install older than the bump fails here: reinstall).
    assert importlib.metadata.version("formation_env") == formation_env.__version__


def test_changelog_has_the_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    sections = re.findall(r"^## \[([^\]]+)\](?: - (\d{4}-\d{2}-\d{2}))?$", text, re.MULTILINE)
    assert sections[0] == ("Unreleased", "")
    assert sections[1][0] == formation_env.__version__ and sections[1][1], "no dated section for this version"
    top = text.split(f"## [{formation_env.__version__}]")[1].split("\n## [")[0]
    assert "### Breaking" in top and 'info["formation_episode"]' in top


def test_metadata_is_complete():
    project = PYPROJECT["project"]
    for field in (
        "name",
        "description",
        "readme",
        "requires-python",
        "license",
        "authors",
        "keywords",
        "classifiers",
        "dependencies",
    ):
        assert project.get(field), f"pyproject [project] has no {field}"
    assert project["license"] == "MIT" and (ROOT / "LICENSE").exists()
    assert not [c for c in project["classifiers"] if c.startswith("License ::")]  # SPDX expression instead


def test_shipped_model_is_package_data():
    patterns = PYPROJECT["tool"]["setuptools"]["package-data"]["baselines"]
    models = ROOT / "baselines" / "models"
    for f in (
        f"{stem}{ext}"
        for stem in ("ppo_apf_residual", "ppo_position", "ppo_apf_residual_randomised")
        for ext in (".zip", ".json", ".obs_norm.npz")
    ):
        assert (models / f).exists()
        assert any((models / f).match(p.split("/")[-1]) and p.startswith("models/") for p in patterns), f
