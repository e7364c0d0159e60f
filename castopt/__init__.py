"""castopt — trajectory optimisation and real-time control for casting manipulation.

The package is organised by job (see ``docs/architecture.md``):

``castopt.ocp``
    passive optimal-control problem description, direct multiple shooting, solve, status
    and bang-bang (switching-time) refinement.
``castopt.models``
    dynamics of each system, as CasADi expressions and as numba-compilable kernels.
``castopt.analytic``
    closed-form results (1-cable time-optimal solution, ballistic landing point, braking time).
``castopt.core``
    numba kernels on plain float arrays (imports neither casadi nor h5py).
``castopt.lut``, ``castopt.online``, ``castopt.vision``, ``castopt.sim``, ``castopt.figures``
    lookup tables, online controllers, vision, closed-loop simulation, paper figures.
"""

from castopt.errors import CastoptError, ParameterError, SolveError

__version__ = "0.1.0"

__all__ = ["CastoptError", "ParameterError", "SolveError", "__version__"]
