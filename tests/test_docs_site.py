"""The documentation: the MkDocs site builds with --strict (no broken link or anchor, no docstring
reference that does not resolve), its API page documents every public name, and the README is a
front page whose links land on files of the repository."""

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

import cosim
import cosim.testing
import cosim.cli as cli
import fmu_runtime

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """The site built by the venv's mkdocs with --strict into a temporary folder."""
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    assert "WARNING" not in log, log[-4000:]
    return out


def test_the_site_builds_strictly_with_every_page_of_the_nav(site):
    """mkdocs build --strict passes, and each page of mkdocs.yml's nav is in the site."""
    nav = re.findall(r":\s*([\w./-]+\.md)\s*$", (ROOT / "mkdocs.yml").read_text(), re.M)
    assert len(nav) >= 15, nav
    for page in nav:
        built = site / ("index.html" if page == "index.md" else page[:-3] + "/index.html")
        assert built.is_file(), page


def test_the_api_page_documents_every_public_name(site):
    """Every name of cosim's public API, of cosim.testing and of fmu_runtime has its entry."""
    html = (site / "reference" / "api" / "index.html").read_text()
    ids = set(re.findall(r'id="([\w.]+)"', html))
    defined = [spec.split(":") if ":" in spec else (spec, name) for name, spec in cosim._API.items()]
    wanted = [f"{module}.{attr}" for module, attr in defined]
    wanted += [f"cosim.testing.{n}" for n in cosim.testing.__all__]
    wanted += [f"fmu_runtime.{n}" for n in fmu_runtime.__all__]
    missing = [w for w in wanted if w not in ids]
    assert not missing, missing


def test_the_readme_is_a_front_page_whose_links_exist():
    """At most 12 KB, the two commands for a fresh machine, and every relative link a file here."""
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= 12 * 1024, len(text.encode())
    assert "./run.sh" in text and "./test.sh" in text
    links = [m for m in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text) if "://" not in m]
    assert links
    missing = [m for m in links if not (ROOT / m).exists()]
    assert not missing, missing


def test_no_page_points_outside_the_repository():
    """README and docs name no folder a user of the repository cannot open (the design notes)."""
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in pages
            for i, line in enumerate(p.read_text().splitlines(), 1) if re.search(r"\bshared/", line)]
    assert not hits, hits


def _help(*args: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        cli.main([*args, "--help"])
    return out.getvalue()


def test_the_cli_reference_names_every_command_and_option():
    """docs/reference/cli.md has each command of `cosim --help` and each option of its `--help`."""
    page = (ROOT / "docs" / "reference" / "cli.md").read_text()
    commands = re.search(r"\{([\w,-]+)\}", _help()).group(1).split(",")
    assert len(commands) >= 10, commands
    missing = [c for c in commands if f"cosim {c}" not in page]
    for c in commands:
        options = set(re.findall(r"^\s+(?:-\w, )?(--[\w-]+)", _help(c), re.M)) - {"--help"}
        missing += [f"{c} {o}" for o in sorted(options) if not re.search(re.escape(o) + r"\b", page)]
    assert not missing, missing
