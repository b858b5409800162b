"""The control lock: ``POST /api/control/acquire``, ``/release``, ``/renew``."""

from __future__ import annotations

from fastapi import APIRouter

from server.console.routes.deps import WRITE, Holder, HubDep, LeaseDep, Operator
from server.console.schemas import AcquireBody, LeaseOut, Ok

router = APIRouter(prefix="/api/control")


@router.post("/acquire", response_model=LeaseOut, responses=WRITE)
def acquire(hub: HubDep, _token: Operator, body: AcquireBody | None = None) -> LeaseOut:
    b = body or AcquireBody()
    return LeaseOut(lease=hub.acquire_as(b.owner, b.force), owner=b.owner)


@router.post("/release", response_model=Ok, responses=WRITE)
def release(hub: HubDep, _token: Operator, lease: LeaseDep) -> Ok:
    hub.release_lease(lease)
    return Ok()


@router.post("/renew", response_model=Ok, responses=WRITE, description="Refresh the lease timer.")
def renew(_owner: Holder) -> Ok:
    return Ok()
