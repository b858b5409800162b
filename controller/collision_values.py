"""Whole-arm contact detection's values (issue 23): the operator's setting (``CollisionSetting``, a command) and the
detector's state after a step (``CollisionStatus``, in ``Step.collision``). The detector is ``controller.collision``.

Units: joint torques [N m], per joint in the arm's joint order; the hand's force [N]. The bounds below are the one
source of each limit (the REST schema and the settings derive theirs from them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

CollisionReaction = Literal["stop", "retract"]
COLLISION_REACTIONS: tuple[CollisionReaction, ...] = get_args(CollisionReaction)
#: Sensitivity: the thresholds are ``BASE_MARGIN / sensitivity`` times the friction band's bound (higher: more
#: sensitive). Inclusive bounds.
SENSITIVITY_BOUNDS = (0.25, 4.0)
#: A per-joint threshold override (``collision_threshold_nm`` in the settings) stays within these [N m].
THRESHOLD_BOUNDS_NM = (0.05, 200.0)
#: The Cartesian hand threshold (``collision_hand_n``) stays within these [N].
HAND_THRESHOLD_BOUNDS_N = (1.0, 1000.0)
#: How far ``retract`` backs the set-point off along the residual's direction [m], and how fast [m/s].
RETRACT_DISTANCE_M = 0.010
RETRACT_SPEED_M_S = 0.02


@dataclass(frozen=True)
class CollisionSetting:
    """Whole-arm contact detection on or off, its reflex (``stop``: latched fault ``collision``; ``retract``: the
    set-point backs off ``RETRACT_DISTANCE_M`` along the residual first, then holds and latches) and its
    sensitivity (``SENSITIVITY_BOUNDS``; 1 = the default margin)."""

    enabled: bool = True
    reaction: CollisionReaction = "stop"
    sensitivity: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ValueError(f"enabled must be a bool, got {self.enabled!r}")
        if self.reaction not in COLLISION_REACTIONS:
            raise ValueError(f"reaction must be one of {COLLISION_REACTIONS}, got {self.reaction!r}")
        s = self.sensitivity
        lo, hi = SENSITIVITY_BOUNDS
        if isinstance(s, bool) or not isinstance(s, (int, float)) or not math.isfinite(s) or not lo <= s <= hi:
            raise ValueError(f"sensitivity must be a number within [{lo:g}, {hi:g}], got {s!r}")
        object.__setattr__(self, "sensitivity", float(s))


@dataclass(frozen=True)
class CollisionStatus:
    """The contact detector after a step. enabled: the operator's switch; armed: it is watching now (the
    observer of the external joint torques runs: drives enabled and settled); reaction, sensitivity: the setting;
    margin: the friction band's multiplier in force (``BASE_MARGIN / sensitivity``); residual_nm (nq,): the
    external joint torque no hand force explains [N m]; threshold_nm (nq,): each joint's threshold [N m];
    hand_n: the hand force's magnitude the detector compares with hand_threshold_n [N]; link: the link the last
    detected contact was on (``link1`` .. ``linkN``, ``hand``), until reset, else None; retracting: the ``retract``
    reflex is backing the set-point off (its fault latches when it ends). The per-joint values are tuples of floats
    (made in one compiled call per tick: no arrays to build)."""

    enabled: bool
    armed: bool
    reaction: CollisionReaction
    sensitivity: float
    margin: float
    residual_nm: tuple[float, ...]
    threshold_nm: tuple[float, ...]
    hand_n: float
    hand_threshold_n: float
    link: str | None = None
    retracting: bool = False
