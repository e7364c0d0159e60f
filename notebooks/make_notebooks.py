"""Write the notebooks of this folder from their cell sources (stored without outputs).

Run ``python notebooks/make_notebooks.py`` after editing a notebook's cells here; the tests execute
every ``notebooks/*.ipynb``.
"""

from __future__ import annotations

from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent

NOTEBOOKS: dict[str, list[tuple[str, str]]] = {}


def notebook(name: str, cells: list[tuple[str, str]]) -> None:
    """Register a notebook: ``cells`` are ``("md" | "code", source)`` pairs."""
    NOTEBOOKS[name] = cells


notebook("01_one_cable.ipynb", [
    ("md", "# The 1-cable mechanism (Problem 2)\n\n"
           "A mass on a line pulled towards the origin by a cable, `m x'' = -sign(x) u`, "
           "`u in [0, u_max]`. The time-optimal control is bang-bang; castopt solves it in closed "
           "form (Pontryagin, `docs/one-cable.md`) and numerically (multiple shooting on phases "
           "split at `x = 0`, then switching-time refinement). The two agree to solver "
           "precision."),
    ("code", "from castopt.models.one_cable import OneCable\n"
             "from castopt.problems import load_problem_file\n\n"
             "model = OneCable.from_file(load_problem_file('one_cable'))\n"
             "exact = model.analytic(x0=1.0, v0=0.0, xt=0.5)\n"
             "numeric = model.numeric(x0=1.0, v0=0.0, xt=0.5)\n"
             "print('analytic tf', exact.tf, 'numeric tf', numeric.tf, numeric.status.value)\n"
             "print('arcs (u, side):', numeric.arc_sequence())\n"
             "assert numeric.success and abs(numeric.tf - exact.tf) < 1e-8 * exact.tf\n"
             "assert numeric.arc_sequence() == exact.arc_sequence()"),
    ("md", "The grid solution alone is only as good as its grid; the refinement makes the "
           "switching times exact:"),
    ("code", "print('grid tf error   ', abs(numeric.grid.tf - exact.tf) / exact.tf)\n"
             "print('refined tf error', abs(numeric.tf - exact.tf) / exact.tf)\n"
             "print('switching times ', numeric.switching_times)\n"
             "print('crossings of 0  ', numeric.crossing_times)"),
    ("md", "Fig. 7: optimal trajectories in the phase plane with the switching curves."),
    ("code", "from castopt.figures import fig7\n\nfig = fig7.make(quick=True)\nfig"),
])

notebook("02_planar_steering.ipynb", [
    ("md", "# Planar steering (Problem 10) and impulse-based control\n\n"
           "After the throw the end-effector is a point mass pulled by the tether towards the "
           "departure point H. Impulse-based control brakes the tether when its length equals "
           "the distance from H to the target (the braking time, a quartic root); the "
           "piecewise-constant method chooses the tension by optimisation."),
    ("code", "from castopt.analytic.ballistic import landing_point, solve_braking\n"
             "from castopt.models.planar_steering import load\n\n"
             "steering = load()\n"
             "print('throw state', steering.xi0, 'H', steering.H)\n"
             "print('free flight lands at x =', landing_point(steering.xi0, g=steering.model.g))\n"
             "for x in (2.0, 1.8, 1.6):\n"
             "    b = solve_braking(steering.xi0, steering.H, (x, 0.0), g=steering.model.g)\n"
             "    print(f'target {x} m: braking time {b.t_b:.4f} s')"),
    ("md", "Problem 10 in its general form (tension piecewise constant on N intervals) and in "
           "the paper's online form (one constant tension):"),
    ("code", "general = steering.solve((1.8, 0.0), form='general')\n"
             "constant = steering.solve((1.8, 0.0), form='constant')\n"
             "for r in (general, constant):\n"
             "    print({k: v for k, v in r.as_dict().items() if k in "
             "('form', 'status', 'tf_s', 'miss_m', 'tension_N')})\n"
             "assert general.success"),
    ("code", "from castopt.figures import fig4, fig5\n\nfig4.make(quick=True)"),
    ("code", "fig5.make(quick=True)"),
])

notebook("06_vision.ipynb", [
    ("md", "# Vision: calibration and target tracking\n\n"
           "Synthetic 640x480 frames of the throwing plane (red calibration markers, blue "
           "target), a homography from the markers, and contour detection of the target."),
    ("code", "import numpy as np\n"
             "from castopt.vision import CameraModel, Renderer, SceneOptions, Tracker, "
             "random_targets\n\n"
             "camera = CameraModel()\n"
             "renderer = Renderer(camera)\n"
             "tracker = Tracker(camera=camera)\n"
             "opts = SceneOptions(noise_sigma=2.0)\n"
             "errors = []\n"
             "for k, p in enumerate(random_targets(50, seed=3)):\n"
             "    res = tracker.process(renderer.render(p, opts, seed=k), timestamp=k / 16)\n"
             "    assert res.ok, res.message\n"
             "    errors.append(np.hypot(*(np.asarray(res.position) - p)))\n"
             "print(f'RMS error {1e3 * np.sqrt(np.mean(np.square(errors))):.3f} mm "
             "(paper: 4 mm)')"),
    ("code", "from castopt.figures import fig14\n\nfig14.make(quick=True)"),
])


def main() -> None:
    """Write every registered notebook (no outputs)."""
    for name, cells in NOTEBOOKS.items():
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                     "language": "python"}
        nb.cells = [nbformat.v4.new_markdown_cell(src) if kind == "md"
                    else nbformat.v4.new_code_cell(src) for kind, src in cells]
        nbformat.write(nb, HERE / name)


if __name__ == "__main__":
    main()
