"""The tutorial (docs/tutorial.md, notebooks/00_your_own_problem.ipynb, README "Your own
problem"): each problem is at most 20 lines of user code, the page shows the notebook's code
verbatim, and the notebook is what its generator writes."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "00_your_own_problem.ipynb"
TUTORIAL = ROOT / "docs" / "tutorial.md"
PROBLEM_TAG = "tutorial-problem"
MAX_LINES = 20


def code_lines(source: str) -> list[str]:
    """The lines of user code: not blank, not only a comment."""
    return [ln for ln in source.splitlines() if ln.strip() and not ln.strip().startswith("#")]


def problem_cells() -> list[str]:
    nb = nbformat.read(NOTEBOOK, as_version=4)
    return [c.source for c in nb.cells
            if c.cell_type == "code" and PROBLEM_TAG in c.get("metadata", {}).get("tags", [])]


def python_blocks(markdown: str) -> list[str]:
    return [m.group(1).rstrip("\n") for m in
            re.finditer(r"^```python\n(.*?)^```", markdown, flags=re.S | re.M)]


def test_code_lines_counts_only_code():
    assert code_lines("a = 1\n\n# note\n  # indented note\nb = 2  # trailing\n") == \
        ["a = 1", "b = 2  # trailing"]


def test_each_tutorial_problem_is_at_most_20_lines():
    cells = problem_cells()
    assert len(cells) == 2  # the double integrator and Zermelo
    for src in cells:
        n = len(code_lines(src))
        assert 5 <= n <= MAX_LINES, f"{n} lines of user code:\n{src}"
    for src, calls in zip(cells, [("Ocp(", ".solve(", "refine=True", ".plot(", ".save("),
                                  ("OptimalControlProblem(", "solve(", "refine_switching(",
                                   ".plot(", ".save(")], strict=True):
        assert all(c in src for c in calls), calls  # defined, solved, refined, plotted, stored


def test_the_tutorial_page_shows_each_problem_verbatim():
    blocks = python_blocks(TUTORIAL.read_text())
    for src in problem_cells():
        assert src.rstrip("\n") in blocks, src.splitlines()[0]


def test_the_readme_section_is_short_and_the_tutorial_code():
    readme = (ROOT / "README.md").read_text()
    m = re.search(r"^## Your own problem\n(.*?)(?=^## )", readme, flags=re.S | re.M)
    assert m, "README has no section 'Your own problem'"
    blocks = python_blocks(m.group(1))
    assert len(blocks) == 1 and len(code_lines(blocks[0])) <= MAX_LINES
    assert "docs/tutorial.md" in m.group(1) and "00_your_own_problem" in m.group(1)
    first = problem_cells()[0]
    assert all(line in first.splitlines() for line in blocks[0].splitlines() if line.strip())


def test_the_notebook_is_what_the_generator_writes():
    spec = importlib.util.spec_from_file_location("make_notebooks",
                                                  ROOT / "notebooks" / "make_notebooks.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    nb = nbformat.read(NOTEBOOK, as_version=4)
    cells = gen.NOTEBOOKS[NOTEBOOK.name]
    assert [c.source for c in nb.cells] == [src for _, src in cells]
    assert [PROBLEM_TAG in c.get("metadata", {}).get("tags", []) for c in nb.cells] == \
        [kind == "problem" for kind, _ in cells]
    assert gen.PROBLEM_TAG == PROBLEM_TAG


def test_no_notebook_opens_a_path_relative_to_the_notebooks_folder():
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert "../" not in cell.source and "..\\" not in cell.source, \
                    f"{path.name}: {cell.source}"
