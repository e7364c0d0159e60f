"""The documentation site (``make docs``): every page in the site, a page per public module, and the
notebooks rendered executed with each figure shown once.

The full build (``test_docs_build``) executes every notebook, so it is marked slow; it runs the
command of ``make docs`` (warnings are errors) into a temporary folder.
"""

from __future__ import annotations

import os
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import castopt

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
# pages that are part of another page, not of the site (docs/conf.py exclude_patterns)
NOT_PAGES = {"montecarlo_results/montecarlo.md"}


def public_modules() -> list[str]:
    """``castopt`` and every module under it with no ``_``-prefixed part in its name."""
    names = ["castopt"]
    for info in pkgutil.walk_packages(castopt.__path__, "castopt."):
        if not any(part.startswith("_") for part in info.name.split(".")):
            names.append(info.name)
    return names


def toctree_entries(page: Path) -> set[str]:
    """Entries of the ``{toctree}`` blocks of a MyST page (options and captions left out)."""
    entries: set[str] = set()
    for block in re.findall(r"```\{toctree\}\n(.*?)```", page.read_text(), flags=re.S):
        entries |= {line.strip() for line in block.splitlines()
                    if line.strip() and not line.startswith(":")}
    return entries


def test_every_page_is_in_the_site():
    """Each Markdown page of docs/ is named in the index (a new page needs an entry there)."""
    entries = toctree_entries(DOCS / "index.md")
    pages = {p.relative_to(DOCS).as_posix() for p in DOCS.glob("*.md")} - {"index.md"}
    pages |= {p.relative_to(DOCS).as_posix() for p in DOCS.glob("*/*.md")
              if p.parts[-2] not in ("_build", "api", "notebooks")} - NOT_PAGES
    assert pages, "no page found"
    missing = sorted(p for p in pages if p.removesuffix(".md") not in entries)
    assert not missing, f"pages not in a toctree of docs/index.md: {missing}"
    assert "notebooks/*" in entries and "api/index" in entries


def test_public_modules_found():
    """The module walk the API check relies on sees the package's modules, and no private one."""
    names = public_modules()
    assert {"castopt.ocp.solution", "castopt.cli", "castopt.lut.problems.davide"} <= set(names)
    assert "castopt.commands._util" not in names


def test_module_docstrings_are_valid_restructuredtext():
    """Each public module's docstring parses as reStructuredText without an error (``|a|`` is a
    substitution, an indented formula a block quote): what the full build would stop on, in a
    second. Sphinx's roles are stood in for by literals."""
    import importlib
    import io

    import docutils.core
    from docutils import nodes
    from docutils.parsers.rst import roles

    for role in ("class", "func", "meth", "mod", "attr", "data", "exc", "obj", "ref", "doc"):
        roles.register_generic_role(role, nodes.literal)
    bad = {}
    for name in public_modules():
        doc = importlib.import_module(name).__doc__
        if not doc:
            continue
        errors = io.StringIO()
        docutils.core.publish_doctree(doc, settings_overrides={
            "report_level": 3, "halt_level": 5, "warning_stream": errors})
        if errors.getvalue():
            bad[name] = errors.getvalue().strip()
    assert not bad, bad


def test_page_links_stay_inside_the_site():
    """Every relative link of a page names a file of docs/ itself: a link out of it
    (``../notebooks/...``), or through the ``docs/notebooks`` link to the notebooks folder (MyST
    follows it out of the site), is a warning of the build (link a notebook as
    ``{doc}`notebooks/NAME```)."""
    bad = []
    for page in DOCS.glob("*.md"):
        for target in re.findall(r"\]\(([^)#\s]+)", page.read_text()):
            if re.match(r"[a-z]+:", target):  # http:, mailto:, ...
                continue
            resolved = (DOCS / target).resolve()
            if not resolved.is_relative_to(DOCS.resolve()) or not resolved.exists():
                bad.append((page.name, target))
    assert not bad


@pytest.mark.slow
def test_docs_build(tmp_path):
    out = tmp_path / "html"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]))
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(DOCS), str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, (proc.stdout[-3000:] + "\n" + proc.stderr[-6000:])

    api = out / "api" / "generated"
    missing = [m for m in public_modules() if not (api / f"{m}.html").exists()]
    assert not missing, f"public modules without an API page: {missing}"
    solution = (api / "castopt.ocp.solution.html").read_text()
    assert "castopt.ocp.solution.Solution" in solution  # members are documented, not only listed

    shown = 0
    for path in NOTEBOOKS:
        page = (out / "notebooks" / f"{path.stem}.html").read_text()
        assert "cell_output" in page, f"{path.name} rendered without outputs"
        images = re.findall(r'<img[^>]*src="([^"]+)"', page)
        twice = sorted({src for src in images if images.count(src) > 1})
        assert not twice, f"{path.name} shows a figure more than once: {twice}"
        shown += len(images)
    assert shown >= 1
