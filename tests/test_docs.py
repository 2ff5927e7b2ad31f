"""The documentation: the site (mkdocs + mkdocstrings) builds with `--strict` (no broken
link, no unresolved reference), its API reference documents every public name, and the
README's links point at files that exist."""

import re
import subprocess
import sys
import types
from pathlib import Path

import jaxchute as jc

ROOT = Path(__file__).parents[1]


def _public_names():
    return sorted(
        n
        for n in dir(jc)
        if not n.startswith("_")
        and not isinstance(getattr(jc, n), types.ModuleType)
        and n != "DEFAULT_OPTIMIZER"  # a value, documented with `fit`
    )


def test_the_site_builds_strictly_and_documents_every_public_name(tmp_path):
    site = tmp_path / "site"
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    api = (site / "api" / "index.html").read_text()
    missing = [n for n in _public_names() if f'id="jaxchute.{n}"' not in api]
    assert not missing, missing
    assert 'id="jaxchute.plot.fit_figure"' in api


def test_readme_is_short_and_its_links_exist():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 150
    links = re.findall(r"\]\(([^)#]+)\)", text)
    local = [link for link in links if not link.startswith("http")]
    assert "docs/model.md" in local and "docs/results/fig1_hstop.png" in local
    assert [link for link in local if not (ROOT / link).exists()] == []
