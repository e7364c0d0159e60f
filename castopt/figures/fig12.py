"""Fig. 12: optimal tensions and states of one point-to-point motion with gravity 9.81 m/s^2.

Same layout as Fig. 11 (cable-only bounds, and the paper's symmetric bounds as a labelled
comparison); the target is lower (``targets.p2p_gravity``) since the workspace sags under gravity.
"""

from __future__ import annotations

from castopt.figures.fig11 import point_to_point


def make(overrides: dict[str, str] | None = None, quick: bool = False):
    """Point-to-point motion with gravity."""
    return point_to_point(9.81, "p2p_gravity", overrides, quick, 12)
