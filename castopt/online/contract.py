"""The contract between the closed loop and a steering controller, and its status vocabulary.

A steering controller has one method, ``step(time, state, measurement) -> SteeringCommand``:

- ``state`` is the measured joint state ``(q1, q2, q3, q1d, q2d, q3d)`` (encoders);
- ``measurement`` is the latest :class:`TargetMeasurement` (vision; its ``stamp`` is when the
  frame was taken, which is earlier than ``time`` by the camera delay), or ``None``;
- the command is a tether ``tension`` in ``[0, u_max]`` or the ``brake`` (locks ``q3``).

A controller may also have ``on_throw(time, state)``: the loop calls it once, at the release of
the tether, with the joint state then (the table controllers match the throw to their table
there rather than in the first decision).

Every decision carries a :class:`DecisionStatus`: one set of flags for every controller and the
online kernel (its low bits are :mod:`castopt.core.online`'s ``ST_*`` bits, so a kernel status
converts without a table). :func:`status_text` spells a status in words joined by ``+``.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

from castopt.core import online as ok


@dataclass(frozen=True)
class TargetMeasurement:
    """One vision measurement of the target position ``(x, y)`` [m] taken at ``stamp`` [s]."""

    position: tuple[float, float]
    stamp: float

    @property
    def finite(self) -> bool:
        """Both coordinates and the stamp are finite numbers."""
        return all(math.isfinite(v) for v in (*self.position, self.stamp))


@dataclass(frozen=True)
class SteeringCommand:
    """A steering decision: a tether tension [N] in ``[0, u_max]``, or the brake (locks ``q3``).

    ``hold_until`` [s] says that the command stays as it is until that time unless a new
    measurement arrives; the simulator then runs those periods without calling ``step`` (the
    result is the same as calling it every period). The default ``-inf`` asks to be called at
    the next period.
    """

    tension: float = 0.0
    brake: bool = False
    hold_until: float = -math.inf


BRAKE = SteeringCommand(0.0, True, math.inf)


class DecisionStatus(enum.IntFlag):
    """What a steering decision did (flags; several may hold at once).

    Online kernel (:func:`castopt.core.online.variational_step`, same bit values):

    - ``TABLE``: the nominal came from an interpolated table entry;
    - ``OUTSIDE_TABLE``: the query was outside the table; bounded solve from the nearest entry;
    - ``NO_ENTRY``: no valid entry near the query; started from the last tension;
    - ``AT_BOUND``: the tension is at 0 or ``u_max``;
    - ``CONVERGED`` / ``BUDGET_ENDED`` / ``STALLED``: how the Newton refinement ended;
    - ``NONFINITE``: a non-finite intermediate value; the last finite tension is kept;
    - ``FLIGHT_FAIL``: the flight could not be evaluated.

    Controllers:

    - ``WAITING``: no decision yet;
    - ``MEASUREMENT_NAN_HOLD``: a non-finite measurement; ``STATE_NAN_HOLD``: a non-finite state,
      or a time (or stamp) no control loop reaches (beyond 1e9 s); the last command holds (a
      measurement older than the last one used is ignored altogether);
    - ``SCHEDULED``: a braking time is scheduled; ``NO_BRAKING_TIME``: none exists for this
      measurement, the previous schedule (if any) is kept; ``BRAKED``: the brake is engaged;
    - ``SOLVED`` / ``SOLVE_FAILED_HOLD``: the re-solve succeeded / failed (last command holds);
    - ``PREDICTED``: aimed at the filter's prediction of the target at the arrival time.

    3D loop (:mod:`castopt.online.davide_controller`):

    - ``TARGET_LOST``: the stereo measurement has no position (target lost, ambiguous,
      occluded, inconsistent rays, bad frame); the last plan holds;
    - ``FROZEN``: the arrival is closer than the controller's freeze time; the plan is flown as
      it is (no re-plan).
    """

    NONE = 0
    TABLE = ok.ST_TABLE
    OUTSIDE_TABLE = ok.ST_OUTSIDE
    NO_ENTRY = ok.ST_NO_ENTRY
    AT_BOUND = ok.ST_CLIPPED
    CONVERGED = ok.ST_CONVERGED
    BUDGET_ENDED = ok.ST_BUDGET
    NONFINITE = ok.ST_NONFINITE
    FLIGHT_FAIL = ok.ST_FLIGHT_FAIL
    STALLED = ok.ST_STALLED
    WAITING = 1 << 10
    MEASUREMENT_NAN_HOLD = 1 << 11
    STATE_NAN_HOLD = 1 << 12
    SCHEDULED = 1 << 13
    NO_BRAKING_TIME = 1 << 14
    BRAKED = 1 << 15
    SOLVED = 1 << 16
    SOLVE_FAILED_HOLD = 1 << 17
    PREDICTED = 1 << 18
    TARGET_LOST = 1 << 19
    FROZEN = 1 << 20

    @property
    def text(self) -> str:
        """The flags in words (lower case) joined by ``+``; ``none`` for no flag."""
        return status_text(int(self))

    @property
    def held(self) -> bool:
        """True when the decision kept the previous command because an input was unusable."""
        return bool(self & (DecisionStatus.MEASUREMENT_NAN_HOLD | DecisionStatus.STATE_NAN_HOLD
                            | DecisionStatus.SOLVE_FAILED_HOLD | DecisionStatus.TARGET_LOST))


#: Flags in the order they are spelled.
_ORDER = tuple(s for s in DecisionStatus if s.value)


@functools.lru_cache(maxsize=1024)
def status_text(bits: int) -> str:
    """Words of the status ``bits`` joined by ``+`` (``none`` for 0)."""
    words = [s.name.lower() for s in _ORDER if bits & s.value]
    return "+".join(words) or "none"


@dataclass(frozen=True)
class StepRecord:
    """One decision: time, target aimed at, tension (NaN for the brake law), status, compute time,
    and controller-specific numbers (``extra``) and text (``detail``)."""

    time: float
    target: tuple[float, float]
    tension: float
    status: DecisionStatus
    compute_s: float
    extra: tuple[float, ...] = ()
    detail: str = ""

    @property
    def status_text(self) -> str:
        """The status in words."""
        return status_text(int(self.status))
