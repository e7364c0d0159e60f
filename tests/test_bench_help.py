"""``bench/bench_X.py --help`` prints the usage and runs nothing: every benchmark's ``__main__``
parses its arguments (``bench_lut.py --help`` used to run the whole benchmark and overwrite its
results with the command recorded as ``--help``)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((ROOT / "bench").glob("bench_*.py"))


def _main_block(path: Path) -> ast.If | None:
    for node in ast.parse(path.read_text()).body:
        if (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
                and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__"):
            return node
    return None


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.stem)
def test_main_block_parses_its_arguments(path: Path):
    block = _main_block(path)
    if block is None:  # run only through bench/run.py
        return
    src = ast.unparse(block)
    assert "run_main(" in src or "parse_args" in src or "main_scaling(" in src, (
        f"{path.name}: the __main__ block runs the benchmark without parsing its arguments")


@pytest.mark.parametrize("name", ["bench_lut", "bench_one_cable_agreement"])
def test_help_prints_usage_and_writes_nothing(name: str, tmp_path: Path):
    results = ROOT / "bench" / "results"
    before = {p.name: p.stat().st_mtime_ns for p in results.iterdir()}
    run = subprocess.run([sys.executable, str(ROOT / "bench" / f"{name}.py"), "--help"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.startswith("usage:")
    assert {p.name: p.stat().st_mtime_ns for p in results.iterdir()} == before
    bad = subprocess.run([sys.executable, str(ROOT / "bench" / f"{name}.py"), "--no-such"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert bad.returncode == 2 and "--no-such" in bad.stderr
