"""The simulated world crosses to the console in every state sample, whichever of its optional parts are set:
a timed push (``ExternalForce.duration_s``) and the page's hand spring (``HandSpring.target_m``) take more
numbers than their unset defaults. The sample's world slot was sized by the defaults, so either one made
every tick's publish fail (``ipc_error``: the arm stopped, the tick never reached the recorder)."""

from __future__ import annotations

import pytest

from hardware.backends import open_backend
from hardware.world import ExternalForce, HandSpring, Obstacle, SimWorld
from server.ipc import codec
from server.ipc.state import N_WORLD, StatePacker
from server.ipc.state_decode import StateDecoder


@pytest.mark.parametrize(
    "world",
    [
        SimWorld(),
        SimWorld(force=ExternalForce((10.0, 0.0, -5.0), start_s=1.5, duration_s=0.3)),
        SimWorld(spring=HandSpring(target_m=(0.5, 0.1, 0.2))),
        SimWorld(force=ExternalForce((1.0, 2.0, 3.0), duration_s=2.0), spring=HandSpring(target_m=(0.4, 0.0, 0.3))),
        SimWorld(
            force=ExternalForce((0.0, 0.0, -40.0), duration_s=1.0, link="link3", point_m=(0.1, 0.0, 0.0)),
            spring=HandSpring(target_m=(0.4, 0.0, 0.3)),
            obstacle=Obstacle(enabled=True, shape="plane", point_m=(0.0, 0.0, -0.2), normal=(0.0, 0.0, -1.0)),
        ),
    ],
)
def test_every_world_fits_the_sample_and_decodes_to_itself(world: SimWorld) -> None:
    arm = open_backend("sim", "workpartner", 1000.0)
    from server.control.build import build_loop
    from server.settings import Settings

    try:
        loop = build_loop(Settings(realtime=False), arm)
        loop.paced = False
        snap = loop.run_ticks(2)
        assert snap is not None and len(codec.encode(world)) <= N_WORLD
        packer, decoder = StatePacker(pid=7), StateDecoder(snap.backend)
        got = decoder.decode(packer.pack(snap, world))
        assert got.world == world
        back = decoder.decode(packer.pack(snap, SimWorld()))  # and back to the shorter default
        assert back.world == SimWorld()
    finally:
        arm.close()
