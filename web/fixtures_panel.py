"""The virtual fixtures in the 3D view and the stability guard's line in the status strip.

``FixturesView`` draws each keep-out plane as a thin translucent red slab (``/fixtures/plane_<i>``, offset
5 mm to the forbidden side, its normal drawn as a short line into the allowed side) and the keep-in box as a
green wireframe (``/fixtures/box``); ``show`` re-places them when the configuration changes (everyone sees the
same scene). ``stability_line`` is the guard's state and the nearest fixture's distance, for the status strip.
"""

from __future__ import annotations

import numpy as np
import viser

from controller.commands import MAX_FIXTURE_PLANES, FixturesConfig
from controller.types import Snapshot

PLANE_RGB = (220, 50, 50)
BOX_RGB = (40, 170, 80)
#: Side of the square drawn for a plane [m] (a plane is infinite; this is what the eye needs).
PLANE_SIZE_M = 0.8


def _wxyz_x_to(normal: np.ndarray) -> tuple[float, float, float, float]:
    """The rotation taking local x (the slab's thin side) onto ``normal`` (unit), as a quaternion."""
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(x, normal)
    s, c = float(np.linalg.norm(axis)), float(np.dot(x, normal))
    if s < 1e-9:
        return (1.0, 0.0, 0.0, 0.0) if c > 0 else (0.0, 0.0, 0.0, 1.0)
    half = np.arctan2(s, c) / 2.0
    a = axis / s * np.sin(half)
    return (float(np.cos(half)), float(a[0]), float(a[1]), float(a[2]))


class FixturesView:
    """The fixtures' scene nodes (hidden until configured)."""

    def __init__(self, scene: viser.SceneApi) -> None:
        self.planes = [
            scene.add_box(
                f"/fixtures/plane_{i}",
                color=PLANE_RGB,
                dimensions=(0.01, PLANE_SIZE_M, PLANE_SIZE_M),
                opacity=0.3,
                visible=False,
            )
            for i in range(MAX_FIXTURE_PLANES)
        ]
        self.box = scene.add_box(
            "/fixtures/box", color=BOX_RGB, dimensions=(1.0, 1.0, 1.0), wireframe=True, visible=False
        )
        self.config: FixturesConfig | None = None
        self._active = False

    def show(self, config: FixturesConfig) -> None:
        """Place the nodes for ``config`` (no-op when unchanged)."""
        if config == self.config:
            return
        self.config = config
        for i, node in enumerate(self.planes):
            if i < len(config.planes):
                plane = config.planes[i]
                n = np.asarray(plane.normal, dtype=float)
                node.position = np.asarray(plane.point_m) - n * 0.005
                node.wxyz = _wxyz_x_to(n)
            node.visible = i < len(config.planes)
        if config.box is not None:
            lo, hi = np.asarray(config.box.min_m), np.asarray(config.box.max_m)
            self.box.position = (lo + hi) / 2.0
            size = hi - lo
            self.box.dimensions = (float(size[0]), float(size[1]), float(size[2]))
        self.box.visible = config.box is not None

    def stability_event(self, snap: Snapshot) -> tuple[str, str] | None:
        """(title, text) of a notification when the stability guard starts or stops acting, else None."""
        st = snap.step.stability
        if st.active == self._active:
            return None
        self._active = st.active
        if st.active:
            return "Stability guard acting", f"Oscillation detected: damping x{st.damping_scale:.2f}"
        return "Stability guard relaxed", "Damping back to the gains set"


def stability_line(snap: Snapshot) -> str:
    """The status strip's line: the guard (off / watching / ACTIVE with its scales) and the nearest fixture."""
    st = snap.step.stability
    if not st.enabled:
        guard = "stability guard **off**"
    elif st.active:
        guard = f"stability guard **ACTIVE**: damping x{st.damping_scale:.2f}, stiffness x{st.stiffness_scale:.2f}"
    else:
        guard = "stability guard on"
    d = snap.step.fixture_distance_m
    fixture = "no fixtures" if d is None else f"nearest fixture {1e3 * d:.1f} mm"
    return f"{guard} · {fixture}"
