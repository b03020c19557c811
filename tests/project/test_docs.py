"""The documentation site builds with warnings as errors (a broken link, page or docstring
reference fails), offline, and shows every scenario."""

import os
import re
import subprocess
import sys
from pathlib import Path

import formation_env

ROOT = Path(__file__).resolve().parents[2]


def test_site_builds_strict(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    site = tmp_path / "site"
    # The API reference was generated from the docstrings, and the equations reach MathJax.
    api = (site / "api" / "environments" / "index.html").read_text()
    assert "formation_env.parallel_env" in api and "FormationCore" in api
    assert 'class="arithmatex"' in (site / "physics" / "index.html").read_text()
    obs = (site / "observations-and-actions" / "index.html").read_text()
    assert "slot error" in obs and "Action Space" in obs
    changelog = (site / "changelog" / "index.html").read_text()
    assert f"[{formation_env.__version__}]" in changelog and "--8&lt;--" not in changelog  # the snippet was included


def test_every_scenario_is_pictured():
    page = (ROOT / "docs" / "scenarios.md").read_text()
    for name in formation_env.scenario_names():
        assert f"### `{name}`" in page, name
        assert f"(img/scenarios/{name}.png)" in page, name
        assert (ROOT / "docs" / "img" / "scenarios" / f"{name}.png").stat().st_size < 100_000


def test_readme_links_exist():
    readme = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme):
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to missing {target}"
