"""Write the notebooks of this folder from their cell sources (stored without outputs).

Run ``python notebooks/make_notebooks.py`` after editing a notebook's cells here; the tests execute
every ``notebooks/*.ipynb`` and ``make docs`` renders them executed.

A cell that draws a figure ends with ``;`` (``fig7.make(quick=True);``): the inline backend shows
every figure the cell made once, and a figure that is also the cell's value would be shown a second
time. Cell ids are the cells' positions, so regenerating leaves an unchanged notebook
byte-identical.
"""

from __future__ import annotations

from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent

NOTEBOOKS: dict[str, list[tuple[str, str]]] = {}


#: Tag of the code cells that are a tutorial problem's whole user code (``"problem"`` cells):
#: tests/test_tutorial.py counts their lines and finds each one verbatim in docs/tutorial.md.
PROBLEM_TAG = "tutorial-problem"


def notebook(name: str, cells: list[tuple[str, str]]) -> None:
    """Register a notebook: ``cells`` are ``("md" | "code" | "problem", source)`` pairs
    (``"problem"``: a code cell tagged :data:`PROBLEM_TAG`)."""
    NOTEBOOKS[name] = cells


DOUBLE_INTEGRATOR = """\
from castopt.ocp import Ocp, Solution

ocp = Ocp("double_integrator")
x = ocp.state("x", 1.0, unit="m")           # x(0) = 1 m
v = ocp.state("v", 0.0, unit="m/s")         # v(0) = 0
u = ocp.control("u", -1.0, 1.0, unit="m/s^2")  # |u| <= 1
ocp.der(x, v)                               # x' = v
ocp.der(v, u)                               # v' = u
ocp.at_end(x == 0, v == 0)                  # at rest at the origin at tf
ocp.minimize_time()
sol = ocp.solve(N=40, refine=True)          # multiple shooting, then exact switching times
print(sol.status, sol.tf, sol.switching_times())
fig = sol.plot()                            # axes labelled with the declared units
fig.savefig("double_integrator.png")
sol.save("double_integrator.h5", problem=ocp.problem())
stored = Solution.load("double_integrator.h5", expect=ocp.problem())
fig"""

ZERMELO = """\
import casadi as ca
import numpy as np
from castopt.ocp import MultipleShooting, OptimalControlProblem, Phase, refine_switching, solve

def boat(x, u, p):      # 1 m/s through the water at heading u; the current p[0] * y flows along x
    return ca.vertcat(ca.cos(u) + p[0] * x[1], ca.sin(u))

zermelo = OptimalControlProblem(
    name="zermelo", states=("x", "y"), controls=("heading",), phases=(Phase(boat),),
    x_bounds=([-np.inf, -np.inf], [np.inf, np.inf]), u_bounds=([-np.pi], [np.pi]),
    tf_bounds=(0.01, 20.0), initial_state=[0.0, 0.0], minimize_time=True,
    parameters={"c": 1, "target": 2},                 # values given at solve time
    terminal_constraint=lambda xf, p: xf - p[1:3],    # x(tf) = target
    units={"x": "m", "y": "m", "heading": "rad", "c": "1/s", "target": "m"})
zsol = solve(zermelo, MultipleShooting(N=50), parameters={"c": 1.0, "target": [2.0, 1.0]})
print(zsol.status, zsol.tf)
print(refine_switching(zermelo, zsol, raise_on_failure=False).message)  # not bang-bang
fig = zsol.plot()
zsol.save("zermelo.h5", problem=zermelo)
fig"""

notebook("00_your_own_problem.ipynb", [
    ("md", "# Your own problem\n\n"
           "Two optimal-control problems that are not part of castopt, each defined, solved, "
           "refined (where bang-bang), plotted and stored in at most 20 lines "
           "(`docs/tutorial.md` explains every call). The notebook writes its files into the "
           "working directory.\n\n"
           "## 1. Minimum-time double integrator (the builder `Ocp`)\n\n"
           "`x'' = u`, `|u| <= 1`, from rest at `x = 1` to rest at `x = 0` as fast as possible. "
           "Pontryagin: full braking then full acceleration, `tf = 2`, one switch at `t = 1`."),
    ("problem", DOUBLE_INTEGRATOR),
    ("md", "The refinement makes the switching time exact (the grid alone resolves it to "
           "`tf / N`), and the stored file reads back the same solution:"),
    ("code", "import numpy as np\n\n"
             "assert sol.success and abs(sol.tf - 2.0) < 1e-8\n"
             "assert len(sol.switching_times()['u']) == 1\n"
             "assert abs(sol.switching_times()['u'][0] - 1.0) < 1e-8\n"
             "assert stored.tf == sol.tf and stored.arcs == sol.arcs\n"
             "assert np.array_equal(stored.x, sol.x) and stored.status == sol.status\n"
             "labels = [ax.get_ylabel() for ax in fig.axes if ax.get_visible()]\n"
             "print(labels)\n"
             "assert labels == ['x [m]', 'v [m/s]', 'u [m/s^2]'] and stored.units == sol.units"),
    ("md", "## 2. Zermelo's navigation problem (CasADi functions, parameters)\n\n"
           "A boat at 1 m/s through the water crosses a current `c y` that flows along `x`; "
           "it steers its heading `u` to reach the target in minimum time. The functions "
           "take only the inputs they use (`boat(x, u, p)`: no static variables, so no empty "
           "`s`), the current and the target are parameters given at solve time. The optimal "
           "heading is smooth, so the bang-bang refinement declines (status `not_bang_bang`, "
           "with its reason); instead it obeys Zermelo's navigation formula "
           "`d tan(u) / dt = -c`."),
    ("problem", ZERMELO),
    ("code", "tm = 0.5 * (zsol.t[1:] + zsol.t[:-1])\n"
             "slope = np.polyfit(tm, np.tan(zsol.u[:, 0]), 1)[0]\n"
             "print('d tan(u)/dt =', slope, '(navigation formula: -c = -1)')\n"
             "assert zsol.success and abs(slope + 1.0) < 1e-5\n"
             "assert np.allclose(zsol.x[-1], [2.0, 1.0], atol=1e-8)\n"
             "again = Solution.load('zermelo.h5', expect=zermelo)\n"
             "assert again.tf == zsol.tf and again.units['heading'] == 'rad'"),
])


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
    ("code", "from castopt.figures import fig7\n\nfig7.make(quick=True);"),
])

notebook("02_planar_steering.ipynb", [
    ("md", "# Planar steering (Problem 10) and impulse-based control\n\n"
           "After the throw the end-effector is a point mass pulled by the tether towards the "
           "departure point H. Impulse-based control brakes the tether when its length equals "
           "the distance from H to the target (the braking time, a quartic root); the "
           "piecewise-constant method chooses the tension by optimisation."),
    ("code", "from castopt.analytic.ballistic import landing_point, solve_braking\n"
             "from castopt.problems import load_model\n\n"
             "steering = load_model('planar_steering')\n"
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
             "    keys = ('form', 'status', 'tf_s', 'miss_m', 'tension_N')\n"
             "    print({k: v for k, v in r.as_dict().items() if k in keys})\n"
             "assert general.success"),
    ("code", "from castopt.figures import fig4, fig5\n\nfig4.make(quick=True);"),
    ("code", "fig5.make(quick=True);"),
])

notebook("03_davide_3d.ipynb", [
    ("md", "# DAVIDE: 3-cable minimum-time steering (Eq. 12)\n\n"
           "Three cables pull the end-effector towards the corners of a triangular platform "
           "that turned about the vertical axis before the throw. The throwing angle is a static "
           "decision variable of one built NLP; the target is an NLP parameter. The minimum "
           "time is bang-bang; the refinement makes the switching times exact and an "
           "independent integration checks the result."),
    ("code", "import numpy as np\n\n"
             "from castopt.models.davide_ocp import DavideMinTime\n"
             "from castopt.problems import load_problem_file\n\n"
             "solver = DavideMinTime.from_file(load_problem_file('davide_3d'))\n"
             "target = np.array([1.5, 0.0, 0.0])\n"
             "sweep = solver.sweep(target, n=8, continuation=False)\n"
             "for rel, tf in zip(sweep.relative, sweep.tf, strict=True):\n"
             "    print(f'alpha0 - bearing = {rel:5.2f} rad: tf = {tf:.4f} s')"),
    ("code", "best = sweep.alpha0[sweep.best(1)[0]]\n"
             "res = solver.solve_at(target, best)\n"
             "print(res.status.value, 'tf =', res.tf, 'defect of the independent check', "
             "res.defect)\n"
             "print('switching times per cable:', res.refined.switching_times())\n"
             "assert res.success and res.defect < 1e-8\n"
             "assert np.all(res.refined.u >= 0) and np.all(res.refined.u <= solver.geom.u_max)"),
    ("code", "from castopt.figures import fig11\n\nfig11.make(quick=True);"),
])

notebook("04_lookup_tables.ipynb", [
    ("md", "# Lookup tables\n\n"
           "Solutions over grids are stored in HDF5 tables (`docs/lut-format.md`) with the digest "
           "of the problem definition and solver options; loading with `expect=` refuses a "
           "table made for other parameters, and failed grid points are never interpolated. "
           "Here: a small 1-cable table built now, and the shipped DAVIDE table."),
    ("code", "import tempfile\n"
             "from pathlib import Path\n\n"
             "from castopt.lut.build import build_table\n"
             "from castopt.lut.spec import load_spec\n"
             "from castopt.lut.table import LookupTable, check_table\n"
             "from castopt.problems import load_problem_file\n\n"
             "spec = load_spec('one_cable', {'grid.x0.num': '7', 'grid.v0.num': '7'})\n"
             "path = Path(tempfile.mkdtemp()) / 'one_cable_small.h5'\n"
             "report = build_table(spec, path, progress=False)\n"
             "print(report)\n"
             "print(check_table(path)['ok'])"),
    ("code", "table = LookupTable.load(path, expect=load_problem_file('one_cable'))\n"
             "entry = table.query((0.9, -0.3))\n"
             "print(entry.status, 'tf =', entry['tf'])\n"
             "print('failed points:', table.failed())"),
    ("code", "from castopt.errors import TableError\n\n"
             "try:\n"
             "    LookupTable.load(path, expect=load_problem_file('one_cable', {'u_max': '2'}))\n"
             "except TableError as exc:\n"
             "    print('refused:', exc)"),
    ("md", "The committed tables live in the package's `lut/` folder "
           "(`castopt.lut.spec.SPEC_DIR`), wherever the notebook runs from:"),
    ("code", "from castopt.lut.spec import SPEC_DIR\n\n"
             "davide = LookupTable.load(SPEC_DIR / 'davide.h5', "
             "expect=load_problem_file('davide_3d'))\n"
             "q = davide.query((0.0, 1.5, 0.0))  # rotated onto the (distance, height) grid\n"
             "print(q.status, 'tf =', q['tf'], 'alpha0 =', q['alpha0'])"),
])

notebook("05_closed_loop.ipynb", [
    ("md", "# Closed loop: catching a moving target with the planar manipulator\n\n"
           "The planar casting manipulator swings up, throws and is steered while a camera "
           "measures the target every 62.5 ms (with delay and noise). The experiment of "
           "Sec. IV-C: target detected at 1.81 m moving towards the base at 0.5 m/s, "
           "control updates about every 0.25 s. The throw is planned so that the free flight "
           "lands beyond the furthest point the target can reach; the predictive controller "
           "re-optimises a constant tension at every measurement towards the target predicted "
           "at the arrival time (constant-velocity Kalman filter)."),
    ("code", "from castopt.sim.experiment import sec4c_experiment, summary_table\n\n"
             "results = sec4c_experiment(controllers=('impulse', 'variational', 'predictive'))\n"
             "for row in summary_table(results):\n"
             "    print(row)\n"
             "assert results['predictive'].summary['caught']\n"
             "print('throw plan:', results['predictive'].summary['throw']['plan'])\n"
             "print('reachable at the throw [m]:', "
             "results['predictive'].summary['throw']['reachable_interval'])"),
    ("code", "from castopt.figures import fig17\n\nfig17.draw(results);"),
    ("md", "The same target receding from the base (`direction=(1, 0)`):"),
    ("code", "away = sec4c_experiment(controllers=('predictive',), direction=(1.0, 0.0))\n"
             "print(summary_table(away))\n"
             "assert away['predictive'].summary['caught']"),
])

notebook("06_vision.ipynb", [
    ("md", "# Vision: calibration and target tracking\n\n"
           "Synthetic 640x480 frames of the throwing plane (red calibration markers, blue "
           "target), a homography from the markers, and contour detection of the target."),
    ("code", "import numpy as np\n\n"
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
    ("code", "from castopt.figures import fig14\n\nfig14.make(quick=True);"),
])

notebook("07_davide_closed_loop.ipynb", [
    ("md", "# DAVIDE in 3D closed loop: catching a moving target seen in stereo\n\n"
           "The 3-cable DAVIDE robot throws its end-effector and steers it with the three "
           "cable tensions to a target moving in 3D, seen by two calibrated cameras "
           "(62.5 ms frames, 20 ms delay, 2-6 mm noise). The target is watched for 8 frames "
           "before the throw; the throw is planned from the DAVIDE table (the entry turned to "
           "the target's bearing, deformed to the predicted catch state); during the flight "
           "the closed loop corrects the plan at every frame from the measured end-effector "
           "state and a Kalman-filtered target, with an estimate of the mass, the attachment "
           "points and the wind. The open-loop baseline flies the throw's plan unchanged "
           "(`docs/davide-closed-loop.md`)."),
    ("code", "import math\n\n"
             "from castopt.models.davide_ocp import DavideMinTime\n"
             "from castopt.online.davide_controller import make_controller\n"
             "from castopt.online.davide_plan import TableSeed\n"
             "from castopt.problems import load_problem_file\n"
             "from castopt.sim.davide_loop import DavideLoop, DavideScenario\n\n"
             "seed = TableSeed(DavideMinTime.from_file(load_problem_file('davide_3d')))\n"
             "bearing = 2.0\n"
             "world = DavideScenario(target=(1.5 * math.cos(bearing), 1.5 * math.sin(bearing), "
             "0.1),\n"
             "                       velocity=(0.25, -0.3, 0.05), noise_m=0.004, "
             "mass_error=0.04,\n"
             "                       attach_error=[[0.04] * 3] * 3, wind=(0.35, -0.25), "
             "seed=3)\n"
             "results = {name: DavideLoop(make_controller(name, seed), world).run()\n"
             "           for name in ('closed_loop', 'open_loop')}\n"
             "for name, r in results.items():\n"
             "    s = r.summary\n"
             "    print(f\"{name:12s} caught {s['caught']!s:5s} miss {1e3 * s['miss']:6.1f} mm  "
             "arrival {s['arrival_time']:.3f} s  decisions {s['decisions']}\")\n"
             "assert results['closed_loop'].summary['caught']"),
    ("code", "from castopt.figures import davide_loop\n\n"
             "davide_loop.draw(results, 'closed loop and open loop, same throw');"),
    ("md", "What the closed loop estimated of the plant (true: mass +4 %, wind (0.35, -0.25) "
           "N) and how its decisions ended:"),
    ("code", "closed = results['closed_loop']\n"
             "print('wind estimate [N]:', [round(f, 3) for f in "
             "closed.summary['force_estimate']])\n"
             "print('statuses:', closed.summary['statuses'])\n"
             "print('compute per decision [ms]:', {k: round(1e3 * v, 3) for k, v in "
             "closed.summary['decision_cpu_s'].items()})"),
    ("md", "A small Monte Carlo of issue 16's distribution (the full study: "
           "`castopt montecarlo davide --trials 500`):"),
    ("code", "from castopt.sim.davide_montecarlo import markdown_table, run_montecarlo\n\n"
             "mc = run_montecarlo(6, seed=1, workers=1, controllers=('closed_loop', "
             "'open_loop'), progress=False)\n"
             "print(markdown_table(mc))"),
])


def main() -> None:
    """Write every registered notebook (no outputs)."""
    for name, cells in NOTEBOOKS.items():
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                     "language": "python"}
        nb.cells = [nbformat.v4.new_markdown_cell(src) if kind == "md"
                    else nbformat.v4.new_code_cell(src) for kind, src in cells]
        for k, (cell, (kind, _)) in enumerate(zip(nb.cells, cells, strict=True)):
            cell["id"] = f"cell{k:02d}"
            if kind == "problem":
                cell.metadata["tags"] = [PROBLEM_TAG]
        nbformat.write(nb, HERE / name)


if __name__ == "__main__":
    main()
