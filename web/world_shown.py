"""The simulated world as the 3D view shows it: the wall and the payload last sent from the page or read from
the port (set through REST or another front end), and whether the scene has yet to show them."""

from __future__ import annotations

from dataclasses import dataclass

from hardware.world import Payload, SimWorld, Wall


@dataclass
class WorldShown:
    """Written by the page's actions and its status pass, read by the frame that redraws the world."""

    wall: Wall | None = None
    payload: Payload | None = None
    #: The scene does not show ``wall`` and ``payload`` yet.
    dirty: bool = True

    def sent(self, cmd: Payload | Wall) -> None:
        """A world command this page sent (and the port accepted)."""
        if isinstance(cmd, Payload):
            self.payload = cmd
        else:
            self.wall = cmd
        self.dirty = True

    def sync(self, world: SimWorld | None) -> None:
        """The world as the port has it now (None without a simulated world: nothing changes)."""
        if world is not None and (world.wall, world.payload) != (self.wall, self.payload):
            self.wall, self.payload, self.dirty = world.wall, world.payload, True

    def take_change(self) -> bool:
        """Whether the scene must redraw the world; marks it shown."""
        dirty, self.dirty = self.dirty, False
        return dirty
