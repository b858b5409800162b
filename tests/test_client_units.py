"""The Python client's pure parts, without a console: decoding answers, and the console's error shapes."""

from __future__ import annotations

import math

import pytest
from wpconsole_client.decode import decode, list_of
from wpconsole_client.errors import Invalid, LeaseLost, NotFound, ProtocolMismatch, Refused, Unauthorized, error_for
from wpconsole_client.types import Fault, Gains, RecordingInfo, Replay


def test_an_answer_decodes_into_its_frozen_type() -> None:
    gains = decode(Gains, {"stiffness_n_per_m": [1000, 1000, 1000], "damping_ns_per_m": [1, 2, 3], "mass_kg": [5] * 3})
    assert gains == Gains((1000.0,) * 3, (1.0, 2.0, 3.0), (5.0,) * 3) and isinstance(gains.mass_kg[0], float)
    with pytest.raises(AttributeError):
        gains.mass_kg = (1.0, 1.0, 1.0)  # type: ignore[misc]
    rec = decode(RecordingInfo, {"id": "a", "name": "a", "running": True, "samples": 3, "drops": 0, "started_s": 1.5,
                                 "stopped_s": None, "added_later": {"x": 1}})  # fmt: skip
    assert rec.stopped_s is None and rec.samples == 3  # a field the client does not know is ignored
    assert math.isnan(decode(Fault, {"code": "nan", "message": "m", "t_s": "nan"}).t_s)  # non-finite as text
    assert list_of(Replay)([{"id": "x", "phase": "approach", "progress": 0}]) == (Replay("x", "approach", 0.0),)


def test_an_answer_that_does_not_fit_names_the_field() -> None:
    with pytest.raises(ProtocolMismatch, match=r"Gains: the console's answer has no 'mass_kg'"):
        decode(Gains, {"stiffness_n_per_m": [1, 1, 1], "damping_ns_per_m": [1, 1, 1]})
    with pytest.raises(ProtocolMismatch, match=r"Gains.mass_kg: expected 3 values, got 2"):
        decode(Gains, {"stiffness_n_per_m": [1, 1, 1], "damping_ns_per_m": [1, 1, 1], "mass_kg": [1, 1]})
    with pytest.raises(ProtocolMismatch, match=r"RecordingInfo.samples: expected int, got True"):
        decode(RecordingInfo, {"id": "a", "name": "a", "running": True, "samples": True, "drops": 0,
                               "started_s": 1.0, "stopped_s": None})  # fmt: skip


def test_the_consoles_error_shapes_become_its_exceptions() -> None:
    fastapi_422 = {"detail": [{"loc": ["body", "stiffness_n_per_m", 0], "msg": "Input should be >= 0", "type": "x"}]}
    err = error_for(422, fastapi_422, method="PUT", path="/api/gains", holding_lease=True)
    assert isinstance(err, Invalid) and err.field == "stiffness_n_per_m.0"
    assert str(err) == "PUT /api/gains: HTTP 422: stiffness_n_per_m.0: Input should be >= 0"
    replay_422 = {"detail": "replay refused: point 3 is outside the workspace"}
    err = error_for(422, replay_422, method="POST", path="/api/teach/x/replay", holding_lease=True)
    assert isinstance(err, Invalid) and err.field is None and err.detail == replay_422["detail"]
    held = {"detail": "control lock held by 'other': send its lease in X-Control-Lease"}
    assert type(error_for(409, held, method="PUT", path="/api/mode", holding_lease=True)) is LeaseLost
    assert type(error_for(409, held, method="PUT", path="/api/mode", holding_lease=False)) is Refused
    loop = {"detail": "enable refused: the arm is stopped; reset first"}
    assert type(error_for(409, loop, method="POST", path="/api/enable", holding_lease=True)) is Refused
    assert isinstance(
        error_for(403, {"detail": "wrong operator token"}, method="", path="", holding_lease=False), Unauthorized
    )
    assert isinstance(error_for(404, {"detail": "no"}, method="", path="", holding_lease=False), NotFound)
