"""The admittance controller's state, and what the operator may change between ticks: payload, re-bias of the
wrist sensor, virtual fixtures, the stability guard, gains, replay start and stop (``controller.controller``
runs the tick over this state)."""

from __future__ import annotations

import math

import numpy as np

from controller.admittance import Admittance
from controller.collision import CollisionDetector
from controller.collision_values import CollisionSetting
from controller.commands import FixturesConfig, ReplayChunk, ReplayCommand, ReplayStart
from controller.config import ControllerConfig
from controller.fixtures import Fixtures
from controller.force_pipeline import ForcePipeline
from controller.kinematics import ArmModel
from controller.modes import DEFAULT_MODE, preset_gains
from controller.reach import Reach
from controller.replay import Replay, replay_gains
from controller.retract import Retract
from controller.stability import SWING_CURRENT_N, SWING_N, StabilityGuard
from controller.types import Gains, ModeCommand, axis_index
from hardware.base import Fault, frozen_array

ZERO3 = frozen_array((0.0, 0.0, 0.0))
#: A measured joint this far beyond its hard limit latches ``joint_limit`` [rad].
JOINT_LIMIT_TOL_RAD = 0.01


class ControllerCore:
    """The state of one arm's admittance controller and the operator's commands to it between ticks (the tick
    itself: ``controller.controller.Controller``). One instance per control loop (not thread-safe).

    The tick's vectors are read-only arrays that are replaced, never changed in place, so a ``Step`` holds
    them as they are (no copies); the law's arithmetic on three axes runs on plain floats."""

    def __init__(self, arm: ArmModel, config: ControllerConfig | None = None) -> None:
        if not isinstance(arm, ArmModel):
            raise ValueError(f"arm must be an ArmModel, got {type(arm).__name__}")
        self.arm = arm
        self.config = config if config is not None else ControllerConfig()
        if not isinstance(self.config, ControllerConfig):
            raise ValueError(f"config must be a ControllerConfig, got {type(config).__name__}")
        cfg = self.config
        self._force = ForcePipeline(arm, cfg)  # controller.force_pipeline
        self._mode = DEFAULT_MODE
        self._push_axis = axis_index(DEFAULT_MODE.axis)
        self._gains = preset_gains(DEFAULT_MODE)
        self._adm = Admittance(self._gains, max_offset_m=cfg.max_offset_m, max_speed_m_s=cfg.max_speed_m_s, law=cfg.law)
        self._reach = Reach(arm, cfg)  # controller.reach: workspace guard, IK, joint speed limit
        self._q_min, self._q_max = arm.q_min_rad.tolist(), arm.q_max_rad.tolist()
        #: The joint_limit latch's bounds (limits widened by JOINT_LIMIT_TOL_RAD): a quick test before the reason.
        self._q_floor = [a - JOINT_LIMIT_TOL_RAD for a in self._q_min]
        self._q_ceil = [b + JOINT_LIMIT_TOL_RAD for b in self._q_max]
        self._hold_axes = [not t for t in arm.task_axes.tolist()]
        self._held = tuple(i for i, hold in enumerate(self._hold_axes) if hold)
        self._faults: list[Fault] = []
        self._fault_tuple: tuple[Fault, ...] = ()
        self._need_anchor = True
        self._settled = True
        self._q_cmd = frozen_array(arm.home_q_rad)
        self._last_good_q = self._q_cmd
        self._anchor = self._setpoint = self._p = ZERO3
        self._u = [0.0, 0.0, 0.0]
        self._f_db = [0.0, 0.0, 0.0]
        self._J = np.zeros((6, arm.nq))
        self._q_meas: list[float] = []
        self._replay = Replay()  # its path buffer is allocated here, once
        self._active = False
        self._fixtures = Fixtures()  # in the law, every mode (controller.fixtures)
        swing = SWING_N if cfg.force_source == "sensor" else SWING_CURRENT_N
        self._guard = StabilityGuard(self._gains, swing_n=swing)  # controller.stability
        self._min_mass = min(self._gains.mass_kg)
        #: Whole-arm contact detection (controller.collision) and the retract reflex in progress (or None).
        cur = self._force.current
        self._collision = CollisionDetector(arm.nq, cfg, cur.lam2, cur.band_nm.tolist())
        self._force.watch_currents = self._collision.enabled
        self._retract: Retract | None = None
        self._joint_names = tuple(j.name for j in arm.description.joints)

    # --- public state ------------------------------------------------------------------------------
    @property
    def faults(self) -> tuple[Fault, ...]:
        return self._fault_tuple

    @property
    def mode(self) -> ModeCommand:
        return self._mode

    @property
    def gains(self) -> Gains:
        return self._gains

    @property
    def force_limit_n(self) -> float:
        """|F| above this latches ``force_limit`` [N] (``config.force_limit_n``)."""
        return self.config.force_limit_n

    def reset(self) -> None:
        """Clear latched controller faults; the next step re-anchors at the measured pose."""
        self._faults.clear()
        self._fault_tuple = ()
        self._need_anchor = True
        self._replay.cancel()
        self._retract = None
        self._collision.reset()

    @property
    def collision(self) -> CollisionSetting:
        """Whole-arm contact detection's setting in force (``CollisionSetting``)."""
        return self._collision.setting

    def set_collision(self, setting: CollisionSetting) -> None:
        """Whole-arm contact detection on or off, its reflex and sensitivity (``CollisionSetting``). A retraction in
        progress ends at once, latching its fault (it is a reflex to a contact that happened)."""
        if not isinstance(setting, CollisionSetting):
            raise ValueError(f"setting must be a CollisionSetting, got {type(setting).__name__}")
        self._collision.set(setting)
        self._force.watch_currents = setting.enabled
        self._end_retract()

    def _end_retract(self) -> None:
        """A retraction in progress ends: its ``collision`` fault latches (the controller's ``_latch``)."""
        r = self._retract
        if r is not None:
            self._retract = None
            self._latch("collision", r.done_message(), r.t_s)

    def _latch(self, code: str, message: str, t_s: float) -> None:
        """Latch the controller fault ``code`` (once: the same code again is dropped); the next step re-anchors."""
        if any(f.code == code for f in self._faults):
            return
        t = t_s if math.isfinite(t_s) else 0.0
        self._faults.append(Fault(code=code, message=message, t_s=t, source="controller"))
        self._fault_tuple = tuple(self._faults)
        self._need_anchor = True

    def tare(self) -> None:
        """Restart the force sensor's bias average (the hand must be free)."""
        self._force.tare()
        self._collision.unbase()

    @property
    def payload_kg(self) -> float:
        return self._force.payload_kg

    def set_payload(self, mass_kg: float) -> None:
        """The mass the hand holds [kg] (``PayloadConfig``): both force estimates take its weight out (the sensor's at
        once, the observer's through its lag: the contact detector's copy of the sensor's force moves like it)."""
        before = self._force.sensor.force_n.tolist()
        self._force.set_payload(mass_kg)
        after = self._force.sensor.force_n.tolist()
        self._collision.shift([a - b for a, b in zip(after, before, strict=True)])

    def rebias(self, reanchor: bool = True) -> None:
        """Re-tare the wrist sensor at the present pose (``SensorRebias``). The tare zeroes the force the
        set-point answers to, so with ``reanchor`` the admittance restarts at rest at the present set-point
        (anchor = set-point): it does not spring back by F/K."""
        self._force.sensor.tare()
        self._collision.rebase()
        if reanchor:
            self._anchor = self._setpoint
            self._adm.reset()

    @property
    def fixtures(self) -> FixturesConfig:
        return self._fixtures.config

    def set_fixtures(self, config: FixturesConfig, check: bool = True) -> str | None:
        """Replace the virtual fixtures; refused (the reason returned, nothing changed) when the allowed region
        does not contain the present set-point: a person may be touching the arm, it must not jump.
        ``check`` False: before the first tick (no set-point yet)."""
        trial = Fixtures(config)
        why = trial.refusal(self._setpoint) if check else None
        if why is None:
            self._fixtures = trial
        return why

    def set_stability(self, enabled: bool) -> None:
        """Turn the stability guard on or off (``StabilitySetting``)."""
        self._guard.set_enabled(enabled)

    def payload_problem(self) -> str | None:
        """Why enable must be refused (``ForcePipeline.payload_problem``), or None."""
        return self._force.payload_problem(self.config.payload_tolerance_kg)

    def _set_gains(self, gains: Gains) -> None:
        """The gains in force: the admittance law's, the stability guard's and the fixtures' mass bound."""
        self._gains = gains
        self._adm.set_gains(gains)
        self._guard.set_gains(gains)
        self._min_mass = min(gains.mass_kg)

    def replay_command(self, command: ReplayCommand) -> str | None:
        """Apply a replay command (``controller.replay``); the reason when refused. A start re-anchors at the
        present set-point (no jump), loads the replay's gains and reads mode hold underneath."""
        if isinstance(command, ReplayChunk):
            self._replay.path.load(command)
            return None
        if not isinstance(command, ReplayStart):
            if self._replay.active:
                self._end_replay(reanchor=True)
            return None
        if not self._active or self._need_anchor:
            return "replay refused: the arm is not enabled (or faulted, or stopped)"
        why = self._replay.start(command, self._setpoint)
        if why is not None:
            return why
        self._anchor = self._setpoint
        self._adm.reset()
        self._mode = ModeCommand("hold")
        self._set_gains(replay_gains(command.stiffness_n_per_m))
        return None

    def _end_replay(self, *, reanchor: bool) -> None:
        """Hold (preset gains) at the last point, or with ``reanchor`` where the set-point is (offset 0)."""
        self._replay.cancel()
        if reanchor:
            self._anchor = self._setpoint
            self._adm.reset()
        self._mode = ModeCommand("hold")
        self._set_gains(preset_gains(self._mode))
