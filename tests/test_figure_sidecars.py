"""Every figure's JSON sidecar records a command that redraws that very figure.

Each figure is drawn once through the CLI, then the ``command`` of its sidecar is run as recorded
(in a fresh working folder) and must write the same figure: the same name, the same recorded
data and the same pixels. The quick figures run in the default suite, the others are slow.
"""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest

from castopt.cli import main
from castopt.figures import available

#: Figures whose quick version takes about a second in a warm process.
QUICK = ("fig7", "fig10", "fig15", "fig16", "fig17", "fig18")
SLOW = ("fig4", "fig5", "fig9", "fig11", "fig12", "fig14")
#: Sidecar keys that describe the run, not the figure.
VOLATILE = ("created", "invocation")


def _content(png: Path) -> tuple[dict, np.ndarray]:
    """The sidecar without its run-specific keys, and the image's pixels."""
    import matplotlib.image as mpimg

    side = json.loads(png.with_suffix(".json").read_text())
    for key in VOLATILE:
        side.pop(key, None)
    return side, mpimg.imread(png)


def _same(a, b, rel: float = 1e-6) -> bool:
    """Equal sidecar data, numbers to ``rel`` (fig14's OpenCV calibration differs between runs of
    one process by about 1e-8 relative)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], rel) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y, rel) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=rel)
    return a == b


def _run_recorded(png: Path, cwd: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    """Run the command recorded in ``png``'s sidecar from ``cwd``."""
    words = shlex.split(json.loads(png.with_suffix(".json").read_text())["command"])
    assert words[0] == "castopt"
    cwd.mkdir(parents=True, exist_ok=True)
    monkeypatch.chdir(cwd)
    assert main(words[1:]) == 0, capsys.readouterr().err
    capsys.readouterr()


def test_same_compares_the_data():
    assert _same({"a": [1.0, "x", {"b": 2}]}, {"a": [1.0 + 1e-9, "x", {"b": 2}]})
    assert not _same({"a": [1.0]}, {"a": [1.001]})
    assert not _same({"a": 1}, {"a": 1, "b": 2})
    assert not _same({"a": "x"}, {"a": "y"})


def test_every_figure_is_checked():
    assert set(QUICK) | set(SLOW) == set(available())
    assert not set(QUICK) & set(SLOW)


@pytest.mark.parametrize("name", [*QUICK, *(pytest.param(n, marks=pytest.mark.slow)
                                             for n in SLOW)])
def test_sidecar_command_redraws_the_figure(name, tmp_path, monkeypatch, capsys):
    first = tmp_path / "first"
    assert main(["figures", name, "--quick", "--out", str(first)]) == 0
    capsys.readouterr()
    side, pixels = _content(first / f"{name}.png")
    assert side["figure"] == name and name in side["command"]
    _run_recorded(first / f"{name}.png", tmp_path / "again", monkeypatch, capsys)
    # the recorded command has no --out: it writes to the default folder of its working folder
    again = tmp_path / "again" / "out" / f"{name}.png"
    side2, pixels2 = _content(again)
    assert _same(side2, side), (side2, side)
    assert pixels2.shape == pixels.shape and np.array_equal(pixels2, pixels)


@pytest.mark.parametrize("controller, names", [
    ("impulse", ("fig15", "fig16")),
    pytest.param("predictive", ("fig17", "fig18"), marks=pytest.mark.slow),
])
def test_simulate_out_sidecars_redraw_their_figures(controller, names, tmp_path, monkeypatch,
                                                    capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "planar", "--controller", controller, "--out", str(out)]) == 0
    capsys.readouterr()
    before = {n: _content(out / f"{n}.png") for n in names}
    for n in names:
        side = before[n][0]
        assert side["figure"] == n
        assert shlex.split(side["command"])[1:3] == ["simulate", "planar"]
    # the simulate command draws both figures into its --out folder: run it as recorded
    for n in names:
        (out / f"{n}.png").unlink()
    _run_recorded(out / f"{names[0]}.json", tmp_path / "cwd", monkeypatch, capsys)
    for n in names:
        side, pixels = _content(out / f"{n}.png")
        assert _same(side, before[n][0])
        assert np.array_equal(pixels, before[n][1])


def test_sidecar_command_keeps_the_overrides(tmp_path, monkeypatch, capsys):
    first = tmp_path / "first"
    assert main(["figures", "fig7", "--quick", "--set", "u_max=2.0", "--out", str(first)]) == 0
    capsys.readouterr()
    side, pixels = _content(first / "fig7.png")
    assert side["overrides"] == {"u_max": "2.0"} and "--set u_max=2.0" in side["command"]
    _, default_pixels = _content(_draw_default_fig7(tmp_path, capsys))
    assert not np.array_equal(pixels, default_pixels)  # the override changes the figure
    _run_recorded(first / "fig7.png", tmp_path / "again", monkeypatch, capsys)
    side2, pixels2 = _content(tmp_path / "again" / "out" / "fig7.png")
    assert _same(side2, side) and np.array_equal(pixels2, pixels)


def _draw_default_fig7(tmp_path: Path, capsys) -> Path:
    out = tmp_path / "default"
    assert main(["figures", "fig7", "--quick", "--out", str(out)]) == 0
    capsys.readouterr()
    return out / "fig7.png"


def test_montecarlo_sidecar_command_redraws_its_figure(tmp_path, monkeypatch, capsys):
    """``montecarlo.json`` is the figure's sidecar: strict JSON whose ``command`` is the command
    as typed (not the test runner's argv) and redraws ``montecarlo.png`` pixel for pixel."""
    out = tmp_path / "mc"
    argv = ["montecarlo", "--trials", "2", "--workers", "1", "--no-oracle",
            "--controllers", "impulse,variational", "--out", str(out), "-q"]
    assert main(argv) == 0
    capsys.readouterr()
    text = (out / "montecarlo.json").read_text()
    side = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in montecarlo.json"))
    assert side["figure"] == "montecarlo"
    assert shlex.split(side["command"]) == ["castopt", *argv]
    assert side["feasible_fraction"] is None  # no oracle: unknown, not NaN
    _, pixels = _content(out / "montecarlo.png")
    (out / "montecarlo.png").unlink()
    _run_recorded(out / "montecarlo.png", tmp_path / "cwd", monkeypatch, capsys)
    side2, pixels2 = _content(out / "montecarlo.png")
    drawn = ("trial", "controller", "caught", "miss", "speed", "direction")  # not timings
    assert [[r[k] for k in drawn] for r in side2["rows"]] == \
        [[r[k] for k in drawn] for r in side["rows"]]
    assert pixels2.shape == pixels.shape and np.array_equal(pixels2, pixels)


def test_montecarlo_figure_says_when_the_oracle_did_not_run():
    from castopt.figures.montecarlo import draw
    from castopt.sim.montecarlo import summarise

    rows = [{"trial": i, "controller": "a", "caught": True, "miss": 0.01, "tv": 0.0, "slack": 0,
             "speed": 0.0, "direction": 1.0, "feasible": None} for i in range(3)]
    fig = draw({"rows": rows, "summary": summarise(rows, ("a",)), "trials": 3,
                "feasible_fraction": math.nan})
    title = fig._suptitle.get_text()
    assert "nan" not in title and "oracle not run" in title
