"""The Foxglove schemas and encoders shared by the live server (``server.console.live.foxglove``) and the recordings
(``server.recorder.writer``), so a recording replayed in Foxglove looks the same as the live view.

Every message is JSON with a JSON schema (schema encoding ``jsonschema``, message encoding ``json``): the
Foxglove well-known schema names (``foxglove.FrameTransforms``, ``foxglove.Vector3``) make the 3D panel and
the plots understand them, and the MCAP writer of the recordings writes exactly the same bytes.

- ``/tf`` (``foxglove.FrameTransforms``): base -> link1 -> ... -> link5 -> ee, the frame names being the
  URDF's link names (``ArmModel.to_urdf()``), so the 3D panel animates the URDF.
- ``/hand_force`` (``foxglove.Vector3``): the force on the hand in base axes [N]. A plain vector rather
  than an arrow in a ``SceneUpdate``: the plot panel reads ``/hand_force.x`` directly, the recording keeps
  the number and not a drawing, and the arrow's place and colour (the page's) would be a second source.
- ``/robot_description`` (``std_msgs/String``, field ``data``): the URDF text, which Foxglove's 3D panel
  loads from a topic.
"""

from __future__ import annotations

import itertools
import json
from typing import Any

import numpy as np
import pinocchio as pin

from controller.kinematics import ArmModel

FRAMES_TOPIC = "/tf"
FORCE_TOPIC = "/hand_force"
ROBOT_DESCRIPTION_TOPIC = "/robot_description"

# The fields of Foxglove's own JSON schemas (foxglove-sdk schemas/jsonschema), without their descriptions.
_XYZ = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}, "required": list("xyz")}
_XYZW = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}, "required": list("xyzw")}
_TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_TRANSFORM_FIELDS = ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"]

#: (schema name, JSON schema) of each Foxglove topic, for the live channels and the recordings alike.
SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    FRAMES_TOPIC: (
        "foxglove.FrameTransforms",
        {
            "type": "object",
            "properties": {
                "transforms": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "properties": {
                            "timestamp": _TIME,
                            "parent_frame_id": {"type": "string"},
                            "child_frame_id": {"type": "string"},
                            "translation": _XYZ,
                            "rotation": _XYZW,
                        },
                        "required": _TRANSFORM_FIELDS,
                    },
                }
            },
            "required": ["transforms"],
        },
    ),
    FORCE_TOPIC: ("foxglove.Vector3", _XYZ),
    # std_msgs/String: what the 3D panel's URDF layer reads from a topic (foxglove.RobotDescription is newer
    # than foxglove-sdk 0.30).
    ROBOT_DESCRIPTION_TOPIC: ("std_msgs/String", {"type": "object", "properties": {"data": {"type": "string"}}}),
}


def schema_bytes(topic: str) -> bytes:
    """The JSON schema of ``topic`` as the bytes both the live channel and the MCAP file carry."""
    return json.dumps(SCHEMAS[topic][1]).encode()


class ArmFrames:
    """The frame transforms of one arm from its joint positions. Owns its own ``pin.Data``: one per thread."""

    def __init__(self, arm: ArmModel) -> None:
        self.arm = arm
        self._model = arm.model
        self._data = arm.model.createData()
        bodies = [i for i, f in enumerate(arm.model.frames) if f.type == pin.FrameType.BODY]
        #: (parent link, child link, parent frame id, child frame id) along the serial chain base -> ee.
        self.links: tuple[tuple[str, str, int, int], ...] = tuple(
            (arm.model.frames[p].name, arm.model.frames[c].name, p, c) for p, c in itertools.pairwise(bodies)
        )
        self.urdf = arm.to_urdf()

    def for_thread(self) -> ArmFrames:
        """The same arm's frames with a ``pin.Data`` of their own (for another thread)."""
        return ArmFrames(self.arm)

    @property
    def frame_names(self) -> tuple[str, ...]:
        """base, link1, ..., ee: the URDF's link names in chain order."""
        return (self.links[0][0], *(child for _, child, _, _ in self.links))

    def transforms(self, q_rad: np.ndarray | tuple[float, ...]) -> list[tuple[str, str, np.ndarray]]:
        """(parent, child, [x, y, z, qx, qy, qz, qw]) of each link in its parent [m]."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q_rad, dtype=float))
        oMf = self._data.oMf
        return [(p, c, pin.SE3ToXYZQUAT(oMf[pi].actInv(oMf[ci]))) for p, c, pi, ci in self.links]

    def message(self, q_rad: np.ndarray | tuple[float, ...], stamp_ns: int) -> dict[str, Any] | None:
        """A ``foxglove.FrameTransforms`` message at ``stamp_ns`` [ns since the epoch]; None for a non-finite
        pose (a faulted reading has none to draw, and JSON has no NaN)."""
        if not np.isfinite(q_rad).all():
            return None
        stamp = {"sec": stamp_ns // 1_000_000_000, "nsec": stamp_ns % 1_000_000_000}
        return {
            "transforms": [
                {
                    "timestamp": stamp,
                    "parent_frame_id": parent,
                    "child_frame_id": child,
                    "translation": {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])},
                    "rotation": {"x": float(v[3]), "y": float(v[4]), "z": float(v[5]), "w": float(v[6])},
                }
                for parent, child, v in self.transforms(q_rad)
            ]
        }


def force_message(force_n: np.ndarray | tuple[float, ...]) -> dict[str, float]:
    """A ``foxglove.Vector3`` of the hand force in base axes [N] (non-finite components as 0: JSON has no NaN)."""
    x, y, z = (float(v) if np.isfinite(v) else 0.0 for v in force_n)
    return {"x": x, "y": y, "z": z}


def robot_description_message(urdf: str) -> dict[str, str]:
    return {"data": urdf}
