"""The documentation: the MkDocs site builds with --strict (no broken link or anchor, no docstring
reference that does not resolve), its API page documents every public name, and the README is a
front page whose links land on files of the repository."""

import contextlib
import importlib.util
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


#: a Sphinx role as the docstrings write it (shown literally where the site does not convert it)
SPHINX_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|data|attr|meth|exc|obj|const):`")


def test_the_api_pages_turn_the_docstrings_roles_into_links(site):
    """No :func:`x` etc. left on the API page or a room's page, and a role to a documented name is a
    link to its entry (run_experiment's :class:`RunFailed` to cosim.runs.run.RunFailed, shown as
    written; the master room's :class:`~cosim.master.loop.Master` shown as Master)."""
    rooms = sorted((site / "reference" / "api-rooms").glob("*/index.html"))
    pages = [site / "reference" / "api" / "index.html", *rooms]
    assert len(pages) == 12, pages
    for page in pages:
        found = SPHINX_ROLE.findall(page.read_text())
        assert not found, (page, found[:5])
    html = pages[0].read_text()
    link = re.compile(r'<a class="autorefs autorefs-internal"[^>]* href="#cosim\.runs\.run\.RunFailed">'
                      r"<code>RunFailed</code></a>")
    assert link.search(html)
    master = (site / "reference" / "api-rooms" / "master" / "index.html").read_text()
    assert re.search(r'href="#cosim\.master\.loop\.Master"><code>Master</code></a>', master)


def test_a_role_naming_nothing_fails_the_strict_build(tmp_path):
    """The site's roles extension: a role whose name resolves to nothing is a warning with the file,
    line and role, so mkdocs build --strict fails; ~ shortens the shown name of one that resolves."""
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "mod.py").write_text(
        'def known():\n    """See :func:`~pkg.mod.other`."""\n\n\n'
        'def other():\n    """Something."""\n\n\n'
        'def broken():\n    """Nothing.\n\n    See :func:`missing`.\n    """\n')
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text("# API\n\n::: pkg.mod\n")
    assert "- scripts/sphinx_roles.py:" in (ROOT / "mkdocs.yml").read_text()   # the site's own
    (tmp_path / "mkdocs.yml").write_text(
        "site_name: t\nplugins:\n  - mkdocstrings:\n      handlers:\n        python:\n"
        "          paths: [.]\n          options:\n            docstring_style: numpy\n"
        f"            extensions:\n              - {ROOT / 'scripts' / 'sphinx_roles.py'}:\n"
        "                  packages: [pkg]\n")
    build = [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")]
    proc = subprocess.run(build, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode != 0
    assert "pkg/mod.py:12: :func:`missing` in the docstring of pkg.mod.broken: names nothing in pkg" \
        in proc.stderr, proc.stderr
    (tmp_path / "pkg" / "mod.py").write_text(
        (tmp_path / "pkg" / "mod.py").read_text().replace(":func:`missing`", ":func:`known`"))
    proc = subprocess.run(build, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    html = (tmp_path / "site" / "index.html").read_text()
    assert re.search(r'href="#pkg\.mod\.other"><code>other</code></a>', html)
    assert re.search(r'href="#pkg\.mod\.known"><code>known</code></a>', html)


def test_the_design_page_shows_cosims_rooms_in_the_order_of_the_import_check():
    """docs/explanation/design.md has a row per room of tests/test_import_graph.py's LAYERS, from
    the floor up, each naming its modules or package."""
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tests" / "test_import_graph.py")
    graph = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(graph)
    page = (ROOT / "docs" / "explanation" / "design.md").read_text()
    rows = [line for line in page.splitlines() if line.startswith("| ")]
    found = []
    for room in graph.LAYERS:           # a package by its name, the shared modules by their files
        names = [f"`{room[0]}`"] if len(room) == 1 else [m.rsplit(".", 1)[1] + ".py" for m in room]
        found.append(next((i for i, row in enumerate(rows)
                           if all(n in row.split(" | ")[0] for n in names)), None))
    assert None not in found, list(zip(graph.LAYERS, found))
    assert found == sorted(found), list(zip(graph.LAYERS, found))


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
