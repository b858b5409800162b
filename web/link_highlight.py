"""The link the contact detector last reported (``Step.collision.link``), marked red on the 3D arm until reset.

The arm's meshes are ViserUrdf's (``web.scene``): one GLB node per URDF visual, a child of its link's frame
(``/arm/visual/link1/link2/geometry_2`` is link2's). For each link a red copy of its meshes is made once, hidden,
beside the originals (so it moves with the link); ``show`` swaps a link's originals for its copy while the link is
reported and back when it clears. ``hand`` marks the arm's last link (the hand sits on it). A page update costs a
comparison; the scene changes only when the reported link does.
"""

from __future__ import annotations

import io
from typing import Any

import trimesh
import viser

from controller.types import Snapshot

HIT_RGB = (230, 30, 30)


def _link_of(node_name: str) -> str:
    """The link a mesh node belongs to: its parent frame's name (``visual`` for the base's)."""
    parts = node_name.rsplit("/", 2)
    return parts[-2] if len(parts) >= 2 else ""


def _red_copy(scene: viser.SceneApi, handle: Any) -> Any:
    """A hidden red mesh with the vertices of ``handle``'s GLB, beside it; None when it has no mesh to copy."""
    data = getattr(handle, "glb_data", None)
    if not data:
        return None
    mesh = trimesh.load(io.BytesIO(data), file_type="glb", force="mesh")
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        return None
    return scene.add_mesh_simple(
        f"{handle.name}_hit", mesh.vertices, mesh.faces, color=HIT_RGB, flat_shading=False, visible=False
    )


class LinkHighlight:
    """The red copies of each link's meshes (module doc). ``meshes``: the arm's mesh handles (ViserUrdf's)."""

    def __init__(self, scene: viser.SceneApi, meshes: list[Any], last_link: str) -> None:
        self.last_link = last_link
        self.shown: str | None = None
        #: link -> [(original, red copy)]
        self._pairs: dict[str, list[tuple[Any, Any]]] = {}
        for handle in meshes:
            copy = _red_copy(scene, handle)
            if copy is not None:
                self._pairs.setdefault(_link_of(handle.name), []).append((handle, copy))

    @property
    def links(self) -> tuple[str, ...]:
        """The links that can be marked."""
        return tuple(self._pairs)

    def show(self, snap: Snapshot) -> None:
        """Mark the link ``snap``'s detector reports (none: every link as drawn)."""
        c = snap.step.collision
        link = None if c is None else c.link
        if link == "hand":
            link = self.last_link
        if link == self.shown:
            return
        self._swap(self.shown, hit=False)
        self._swap(link, hit=True)
        self.shown = link

    def _swap(self, link: str | None, hit: bool) -> None:
        for original, copy in self._pairs.get(link or "", ()):
            original.visible = not hit
            copy.visible = hit
