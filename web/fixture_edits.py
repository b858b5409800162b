"""The fixtures edited on the page (``web.fixtures_editor.FixtureActions``), through the port with the lease of the
browser that asked, by the rules of ``PUT /api/fixtures``: a plane's name of 1-32 characters, unique; points within
+-2 m; normal components within +-1, not all zero; at most ``MAX_FIXTURE_PLANES`` planes; a box's min below its
max on every axis; and the loop refuses fixtures that would leave the present set-point in a forbidden region.
A refusal names the rule and changes nothing.
"""

from __future__ import annotations

from controller.commands import FIXTURE_BOUND_M, MAX_FIXTURE_PLANES, FixtureBox, FixturePlane, FixturesConfig
from hardware.values import Vec3, check_vec3
from web.feedback import Feedback, notify
from web.port import ConsolePort, RequestRefused
from web.session import Sessions

MAX_NAME_CHARS = 32


class FixtureEdits:
    """The edits, through ``port`` with the lease of the browser that asked (``FixtureActions``)."""

    def __init__(self, port: ConsolePort, sessions: Sessions, feedback: Feedback) -> None:
        self.port = port
        self.sessions = sessions
        self.feedback = feedback

    def _put(self, client_id: int, what: str, config: FixturesConfig, names: tuple[str, ...]) -> None:
        s = self.sessions.get(client_id)
        if s is None or s.lease is None:
            self.feedback.refuse(client_id, s, f"{what}: take control first")
            return
        try:
            self.port.set_fixtures(s.token, s.lease, config, names)
        except RequestRefused as e:
            self.feedback.refuse(client_id, s, f"{what}: {e}; nothing was changed")
            return
        notify(s, "Fixtures", f"{what}: done", color="green")

    def add_plane(self, client_id: int, name: str, point_m: Vec3, normal: Vec3) -> None:
        config, names = self.port.fixtures(), self.port.fixture_names()
        name = name.strip()
        try:
            if not 1 <= len(name) <= MAX_NAME_CHARS:
                raise ValueError(f"name must be 1-{MAX_NAME_CHARS} characters, got {len(name)}")
            if name in names:
                raise ValueError(f"name {name!r} is taken: remove that plane first or choose another name")
            if len(config.planes) >= MAX_FIXTURE_PLANES:
                raise ValueError(f"planes must be at most {MAX_FIXTURE_PLANES}: remove one first")
            plane = FixturePlane(point_m, check_vec3("normal", normal, -1.0, 1.0))
        except ValueError as e:
            self.feedback.refuse(client_id, self.sessions.get(client_id), f"Add plane: {e}; nothing was changed")
            return
        self._put(client_id, f"Add plane {name!r}", FixturesConfig((*config.planes, plane), config.box), (*names, name))

    def remove_plane(self, client_id: int, name: str) -> None:
        config, names = self.port.fixtures(), self.port.fixture_names()
        if name not in names:
            self.feedback.refuse(client_id, self.sessions.get(client_id), f"Remove plane: no plane named {name!r}")
            return
        i = names.index(name)
        planes = config.planes[:i] + config.planes[i + 1 :]
        self._put(client_id, f"Remove plane {name!r}", FixturesConfig(planes, config.box), names[:i] + names[i + 1 :])

    def set_box(self, client_id: int, box: tuple[Vec3, Vec3] | None) -> None:
        config, names = self.port.fixtures(), self.port.fixture_names()
        try:
            value = None if box is None else FixtureBox(*box)
        except ValueError as e:
            msg = f"Set box: {e} (corners within +-{FIXTURE_BOUND_M:g} m); nothing was changed"
            self.feedback.refuse(client_id, self.sessions.get(client_id), msg)
            return
        self._put(client_id, "Remove box" if box is None else "Set box", FixturesConfig(config.planes, value), names)
