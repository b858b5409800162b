"""The simulated world as the 3D view shows it: the wall, the payload and the obstacle last sent from the page or read
from the port (set through REST or another front end), and whether the scene has yet to show them.

``show_obstacle(scene)`` draws the obstacle (a translucent sphere, or a 1.2 m square for a plane, shifted 5 mm out of
it as the wall is) and hides it when off; the frame that redraws the world calls it next to ``Scene.show_world``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from hardware.world import Obstacle, Payload, SimWorld, Wall

if TYPE_CHECKING:
    import viser

OBSTACLE_RGB = (200, 60, 60)
#: Side of the square that shows a plane obstacle [m].
PLANE_SIDE_M = 1.2


@dataclass
class WorldShown:
    """Written by the page's actions and its status pass, read by the frame that redraws the world."""

    wall: Wall | None = None
    payload: Payload | None = None
    obstacle: Obstacle | None = None
    #: The scene does not show ``wall``, ``payload`` and ``obstacle`` yet.
    dirty: bool = True
    #: The obstacle's scene node (sphere or plane) and the value it was made for, once drawn.
    _node: tuple[Any, Obstacle] | None = field(default=None, init=False, repr=False)

    def sent(self, cmd: Payload | Wall | Obstacle) -> None:
        """A world command this page sent (and the port accepted)."""
        if isinstance(cmd, Payload):
            self.payload = cmd
        elif isinstance(cmd, Obstacle):
            self.obstacle = cmd
        else:
            self.wall = cmd
        self.dirty = True

    def sync(self, world: SimWorld | None) -> None:
        """The world as the port has it now (None without a simulated world: nothing changes)."""
        if world is None:
            return
        now = (world.wall, world.payload, world.obstacle)
        if now != (self.wall, self.payload, self.obstacle):
            self.wall, self.payload, self.obstacle = now
            self.dirty = True

    def take_change(self) -> bool:
        """Whether the scene must redraw the world; marks it shown."""
        dirty, self.dirty = self.dirty, False
        return dirty

    def show_obstacle(self, scene: viser.SceneApi) -> None:
        """Draw ``obstacle`` in ``scene`` when enabled (a new node when its shape or size changed), else hide it."""
        ob, node = self.obstacle, self._node
        on = ob is not None and ob.enabled
        if node is not None and (not on or not _same_node(node[1], ob)):
            node[0].remove()
            node = self._node = None
        if not on or ob is None:
            return
        if node is None:
            if ob.shape == "sphere":
                handle: Any = scene.add_icosphere("/obstacle", radius=ob.radius_m, color=OBSTACLE_RGB, opacity=0.4)
            else:
                dims = (0.01, PLANE_SIDE_M, PLANE_SIDE_M)
                handle = scene.add_box("/obstacle", color=OBSTACLE_RGB, dimensions=dims, opacity=0.3)
            node = self._node = (handle, ob)
        handle = node[0]
        if ob.shape == "sphere":
            handle.position = ob.center_m
        else:
            n = ob.normal
            handle.position = tuple(p + 0.005 * c for p, c in zip(ob.point_m, n, strict=True))
            handle.wxyz = x_to_wxyz(n)
        self._node = (handle, ob)


def _same_node(a: Obstacle, b: Obstacle | None) -> bool:
    """Whether one scene node shows both (its shape and size; positions move)."""
    return b is not None and a.shape == b.shape and a.radius_m == b.radius_m


def x_to_wxyz(n: tuple[float, float, float]) -> tuple[float, float, float, float]:
    """The quaternion (w, x, y, z) turning the x axis onto the unit vector n (a box's thin side onto a normal)."""
    nx, ny, nz = n
    if nx < -1.0 + 1e-9:  # opposite: half a turn about z
        return (0.0, 0.0, 0.0, 1.0)
    # half-way vector trick: q = (1 + x.n, x cross n) normalised
    w, x, y, z = 1.0 + nx, 0.0, -nz, ny
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / norm, x / norm, y / norm, z / norm)
