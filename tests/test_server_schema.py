"""schemathesis against /openapi.json: no 5xx, only documented status codes and bodies, >= 500 cases.

Two of every three cases carry the real token and the current lease (so requests get past the lock and
reach validation and the loop); one in six a wrong token (401); the rest schemathesis' own headers.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import positive_data_acceptance
from schemathesis.schemas import APIOperation
from server_support import TOKEN

from server.console.app import create_app
from server.errors import PortError
from server.inprocess import Runtime, build_runtime
from server.settings import Settings

CASES = {"n": 0, "statuses": set()}  # type: ignore[var-annotated]


_RT = build_runtime(
    Settings(token=TOKEN, viser=False, recordings_dir=Path(tempfile.mkdtemp(prefix="wpconsole-schema-")))
)  # built at collection (cheap); its threads start only when this module's tests run
schema = schemathesis.openapi.from_asgi("/openapi.json", create_app(_RT))


@pytest.fixture(scope="module")
def runtime() -> Iterator[Runtime]:
    _RT.start()
    yield _RT
    _RT.shutdown()


_LEASE = {"id": ""}


def _lease(rt: Runtime) -> str:
    """The current lease, re-acquired when a generated case released or displaced it."""
    try:
        rt.hub.lock.check(_LEASE["id"])
    except PortError:
        _LEASE["id"] = rt.hub.acquire(TOKEN, "schemathesis", force=True)
    return _LEASE["id"]


# One test per operation with its label in the id: `schema.parametrize()` gives every operation the same node id,
# which pytest-xdist's file scheduling (`make test` runs it) collapses into one operation.
OPERATIONS = [result.ok() for result in schema.get_all_operations()]


@pytest.mark.parametrize("operation", OPERATIONS, ids=[op.label for op in OPERATIONS])
def test_openapi_conformance(operation: APIOperation, runtime: Runtime) -> None:
    given(case=operation.as_strategy())(_check_case)(runtime=runtime)


# derandomize: the same cases every run (a random draw once produced no 422 in a whole run of the module)
@settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def _check_case(case: schemathesis.Case, runtime: Runtime) -> None:
    CASES["n"] += 1
    headers = None  # every 6th case: schemathesis' own headers
    if CASES["n"] % 3:
        headers = {"Authorization": f"Bearer {TOKEN}", "X-Control-Lease": _lease(runtime)}
    elif CASES["n"] % 2:
        headers = {"Authorization": "Bearer not-the-token"}
    # PUT /api/fixtures: a box's min_m < max_m on every axis is beyond JSON Schema, so a schema-valid box can be a
    # 422 naming box.max_m (tests/test_fixtures_rest.py); PUT /api/sim/external_force: the schema's link names are
    # every arm's (link1..link8), the served arm's count is not in it (422 naming link beyond its last,
    # tests/test_sim_link_contact.py). Every other check still applies to them.
    excluded = [positive_data_acceptance] if case.path in ("/api/fixtures", "/api/sim/external_force") else None
    response = case.call_and_validate(headers=headers, excluded_checks=excluded)
    assert response.status_code < 500
    CASES["statuses"].add(response.status_code)
    # A recording a case started is stopped again: left running, each wrote every tick for the rest of the module
    # (four of them, 15 % of a core each, the whole run of this file).
    for info in runtime.recordings.list():
        if info.running:
            runtime.recordings.stop(info.id)


def test_enough_cases_ran_and_statuses_were_exercised(runtime: Runtime) -> None:
    print(f"schemathesis: {CASES['n']} cases, statuses {sorted(CASES['statuses'])}")
    assert CASES["n"] >= 500, f"only {CASES['n']} cases"
    assert {200, 401, 409, 422} <= CASES["statuses"], CASES["statuses"]


def test_recordings_dir_is_outside_the_repo(runtime: Runtime) -> None:
    assert not Path(runtime.settings.recordings_dir).resolve().is_relative_to(Path.cwd().resolve())
