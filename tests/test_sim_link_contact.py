"""Contacts on any link of the simulated arm (issue 23): a push on one link acts on the joints as J_point^T f (the
joints beyond the link take nothing), and the fixed obstacle (a sphere or a plane) pushes each link's capsule out
along its normal; the sim reports which links are touched (``SimArm.link_contacts``). Checked against pinocchio's
frame Jacobian at the point, built independently here, and through the held arm's motor currents."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pinocchio as pin
import pytest
from server_support import Served, serve

from hardware.description import workpartner_description
from hardware.model import LINK_RADIUS_M, build_pinocchio_arm
from hardware.sim import SimArm
from hardware.sim.forces import WorldForces
from hardware.sim.link_contact import LinkContacts
from hardware.world import ExternalForce, Obstacle, SimWorld, with_command
from server.ipc import codec
from server.ipc.commands import COMMAND_TYPES, decode_command, encode_command
from server.ipc.state import N_WORLD

DESC = workpartner_description()
HOME = np.array(DESC.home_q_rad)
PUSH = np.array([0.0, 0.0, -40.0])  # [N], base axes
POINT = (0.1, 0.02, 0.0)  # on link3, in its frame [m]
K = Obstacle().stiffness_n_per_m


def point_jacobian(link: int, point_m: tuple[float, float, float], q: np.ndarray = HOME) -> np.ndarray:
    """The linear Jacobian (3, nq) of a point fixed in link ``link``'s frame: pinocchio's, through a frame there."""
    model = build_pinocchio_arm(DESC).model
    frame = pin.Frame("point", link, 0, pin.SE3(np.eye(3), np.array(point_m)), pin.FrameType.OP_FRAME)
    fid = model.addFrame(frame)
    data = model.createData()
    return np.asarray(pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3])


def joint_origins(q: np.ndarray = HOME) -> np.ndarray:
    model = build_pinocchio_arm(DESC).model
    data = model.createData()
    pin.forwardKinematics(model, data, q)
    return np.array([data.oMi[i].translation for i in range(1, model.nq + 1)])


def torques(world: SimWorld, q: np.ndarray = HOME) -> np.ndarray:
    dyn = SimArm(DESC)._physics.dyn
    tau = [0.0] * DESC.nq
    LinkContacts(dyn.model, dyn.ee_frame_id, world).add_torques(tau, 0.0, q, [0.0] * DESC.nq)
    return np.array(tau)


def held_current_change(cmd: ExternalForce | Obstacle, seconds: float = 0.4) -> tuple[np.ndarray, SimArm]:
    """The motor currents' change [A] when ``cmd`` acts on the arm held at home by its drives (frictionless:
    the stiction band would hide the load), averaged over ``seconds`` after settling."""
    arm = SimArm(DESC, friction=False)
    arm.enable()

    def mean(ticks: int) -> np.ndarray:
        for _ in range(150):  # settle
            arm.command(HOME)
        total = np.zeros(DESC.nq)
        for _ in range(ticks):
            arm.command(HOME)
            total += arm.read().current_a
        return total / ticks

    ticks = round(seconds / 0.001)
    before = mean(ticks)
    arm.set_world(cmd)
    return mean(ticks) - before, arm


def amps(tau_nm: np.ndarray) -> np.ndarray:
    """The motor current [A] that holds against external joint torques tau (the motor takes -tau)."""
    return -tau_nm / np.array([j.torque_per_amp_nm for j in DESC.joints])


# --- a push on a link ----------------------------------------------------------------------------------


def test_a_push_on_link3_is_the_points_jacobian_transpose_and_the_held_arm_takes_it() -> None:
    world = SimWorld(force=ExternalForce(tuple(PUSH), link="link3", point_m=POINT))  # type: ignore[arg-type]
    tau = torques(world)
    expected = point_jacobian(3, POINT).T @ PUSH
    assert np.allclose(tau, expected, rtol=1e-12, atol=1e-12)
    assert tau[3] == tau[4] == 0.0 and abs(tau[1]) > 5.0  # the wrist unloaded, the shoulder ~13.6 N m
    change, arm = held_current_change(world.force)
    assert np.allclose(change, amps(expected), atol=0.01), (change, amps(expected))
    (contact,) = arm.link_contacts()
    assert contact.link == "link3" and contact.source == "push" and contact.force_n == tuple(PUSH)
    o3 = joint_origins(arm._physics.dyn.q.copy())[2]  # where the held arm is (its drives yield a little)
    assert np.linalg.norm(np.array(contact.point_m) - o3) == pytest.approx(np.linalg.norm(POINT), abs=1e-12)
    assert np.allclose(arm.applied_force_n(), 0.0)  # not on the hand: not in the hand's (nor the F/T sensor's) force


def test_a_push_on_link2_leaves_joints_3_to_5_unloaded() -> None:
    force = ExternalForce((10.0, 20.0, -30.0), link="link2", point_m=(0.1, 0.0, 0.05))
    tau = torques(SimWorld(force=force))
    assert np.allclose(tau, point_jacobian(2, force.point_m).T @ np.array(force.force_n), atol=1e-12)
    assert tau[2] == tau[3] == tau[4] == 0.0 and abs(tau[1]) > 1.0
    change, _ = held_current_change(force, 0.3)
    assert np.abs(change[2:]).max() < 0.01 and np.allclose(change, amps(tau), atol=0.01)


def test_a_push_on_the_last_link_at_the_tool_point_is_the_hand_push() -> None:
    """link5 at the tool point (WorkPartner's tool offset is zero) = the hand push (the compiled path's J^T f)."""
    assert DESC.tool.offset_m == (0.0, 0.0, 0.0)
    on_link = torques(SimWorld(force=ExternalForce((5.0, -8.0, 12.0), link="link5")))
    model = build_pinocchio_arm(DESC)
    J = pin.computeFrameJacobian(
        model.model, model.model.createData(), HOME, model.ee_frame_id, pin.LOCAL_WORLD_ALIGNED
    )
    assert np.allclose(on_link, J[:3].T @ np.array([5.0, -8.0, 12.0]), atol=1e-12)


def test_the_push_acts_in_its_time_window_only() -> None:
    f = ExternalForce(tuple(PUSH), start_s=1.0, duration_s=0.5, link="link3")  # type: ignore[arg-type]
    dyn = SimArm(DESC)._physics.dyn
    links = LinkContacts(dyn.model, dyn.ee_frame_id, SimWorld(force=f))
    assert [len(links.contacts(t, HOME, [0.0] * 5)) for t in (0.99, 1.0, 1.49, 1.5)] == [0, 1, 1, 0]


def test_a_hand_push_keeps_the_compiled_path_and_a_link_push_takes_the_python_one() -> None:
    g = np.array(DESC.gravity_m_s2)
    hand = WorldForces(SimWorld(force=ExternalForce((1.0, 0.0, 0.0))), g)
    assert hand.has_push and not hand.needs_motion and not hand.has_links
    link = WorldForces(SimWorld(force=ExternalForce((1.0, 0.0, 0.0), link="link2")), g)
    assert not link.has_push and link.needs_motion and link.any_contact and link.push(0.0) is None
    ob = WorldForces(SimWorld(obstacle=Obstacle(enabled=True)), g)
    assert ob.needs_motion and ob.any_contact and not ob.has_push
    assert not WorldForces(SimWorld(force=ExternalForce(link="link2")), g).any_contact  # a zero push: nothing


# --- the obstacle --------------------------------------------------------------------------------------


def forearm() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, end, a unit vector across it in the arm's plane) of link3's segment at home, base axes."""
    o = joint_origins()
    a, b = o[2], o[3]
    u = (b - a) / np.linalg.norm(b - a)
    across = np.cross(u, [0.0, 1.0, 0.0])
    return a, b, across / np.linalg.norm(across)


def test_a_sphere_touching_the_forearm_pushes_it_out_along_the_normal() -> None:
    a, b, across = forearm()
    radius, depth = 0.05, 0.01
    center = (a + b) / 2 + across * (radius + LINK_RADIUS_M - depth)
    ob = Obstacle(enabled=True, shape="sphere", center_m=tuple(center), radius_m=radius)  # type: ignore[arg-type]
    dyn = SimArm(DESC)._physics.dyn
    (c,) = LinkContacts(dyn.model, dyn.ee_frame_id, SimWorld(obstacle=ob)).contacts(0.0, HOME, [0.0] * 5)
    assert c.link == "link3" and c.source == "obstacle" and c.depth_m == pytest.approx(depth, abs=1e-12)
    assert np.allclose(c.force_n, -across * K * depth, atol=1e-9)  # 50 N out of the sphere, along its normal
    mid = (a + b) / 2
    assert np.allclose(c.point_m, mid + across * LINK_RADIUS_M, atol=1e-12)  # on the forearm's surface, facing it
    tau = torques(SimWorld(obstacle=ob))
    assert np.allclose(tau, point_jacobian(3, tuple(_in_link3(mid))).T @ np.array(c.force_n), atol=1e-9)
    assert tau[3] == tau[4] == 0.0
    # the held arm: the currents take it, the forearm yields out of the sphere (the drives are stiff, not rigid)
    change, arm = held_current_change(ob, 0.3)
    (held,) = arm.link_contacts()
    f = np.array(held.force_n)
    assert held.link == "link3" and f @ -across == pytest.approx(np.linalg.norm(f), rel=1e-6)
    assert 0.0 < held.depth_m < depth and np.linalg.norm(f) == pytest.approx(K * held.depth_m, rel=0.02)
    assert np.allclose(change, amps(torques(SimWorld(obstacle=ob), arm._physics.dyn.q.copy())), atol=0.015)
    moved = SimArm(DESC, friction=False)
    away = Obstacle(enabled=True, center_m=tuple(center + across * 2 * depth), radius_m=radius)  # type: ignore[arg-type]
    moved.set_world(away)
    moved.command(HOME)
    assert moved.link_contacts() == ()  # not touching: nothing


def _in_link3(p_base: np.ndarray) -> np.ndarray:
    model = build_pinocchio_arm(DESC).model
    data = model.createData()
    pin.forwardKinematics(model, data, HOME)
    return np.asarray(data.oMi[3].actInv(p_base))


def test_a_plane_under_the_elbow_pushes_up_the_links_that_reach_into_it() -> None:
    a, _, _ = forearm()  # the elbow is the arm's lowest point at home: link2's end and link3's start
    depth = 0.004
    plane = Obstacle(enabled=True, shape="plane", point_m=(0.0, 0.0, a[2] - LINK_RADIUS_M + depth), normal=(0, 0, -1))
    dyn = SimArm(DESC)._physics.dyn
    got = LinkContacts(dyn.model, dyn.ee_frame_id, SimWorld(obstacle=plane)).contacts(0.0, HOME, [0.0] * 5)
    assert sorted(c.link for c in got) == ["link2", "link3"]
    for c in got:
        assert c.depth_m == pytest.approx(depth, abs=1e-12)
        assert np.allclose(c.force_n, (0.0, 0.0, K * depth), atol=1e-9)  # along -normal: up, never a pull
        assert np.allclose(c.point_m, a - (0.0, 0.0, LINK_RADIUS_M), atol=1e-12)
    lower = Obstacle(enabled=True, shape="plane", point_m=(0.0, 0.0, a[2] - LINK_RADIUS_M - 0.001), normal=(0, 0, -1))
    assert LinkContacts(dyn.model, dyn.ee_frame_id, SimWorld(obstacle=lower)).contacts(0.0, HOME, [0.0] * 5) == ()


def test_the_obstacle_damps_the_approach_and_never_pulls() -> None:
    a, b, across = forearm()
    center = (a + b) / 2 + across * (0.05 + LINK_RADIUS_M - 0.001)  # 1 mm in: 5 N of spring
    ob = Obstacle(enabled=True, center_m=tuple(center), radius_m=0.05, damping_ns_per_m=1000.0)  # type: ignore[arg-type]
    dyn = SimArm(DESC)._physics.dyn
    links = LinkContacts(dyn.model, dyn.ee_frame_id, SimWorld(obstacle=ob))
    Jp = point_jacobian(3, tuple(_in_link3((a + b) / 2)))
    v = np.linalg.lstsq(Jp, across * 0.01, rcond=None)[0]  # the forearm's middle moving 1 cm/s into the sphere
    (c,) = links.contacts(0.0, HOME, v.tolist())
    assert np.linalg.norm(c.force_n) == pytest.approx(5.0 + 10.0, rel=1e-6)
    assert links.contacts(0.0, HOME, (-v).tolist()) == ()  # leaving faster than the spring pushes: no pull


# --- validation, world, IPC ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"link": "link9"}, "link"),
        ({"link": "hand"}, "link"),
        ({"link": "link2", "point_m": (float("nan"), 0.0, 0.0)}, "point_m"),
        ({"link": "link2", "point_m": (6.0, 0.0, 0.0)}, "point_m"),
        ({"point_m": (0.1, 0.0, 0.0)}, "point_m"),  # a point needs a link
    ],
)
def test_a_bad_push_is_refused_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        ExternalForce((1.0, 0.0, 0.0), **kwargs)  # type: ignore[arg-type]


def test_the_sim_refuses_a_link_beyond_its_joints() -> None:
    arm = SimArm(DESC)
    with pytest.raises(ValueError, match=r"^link must be one of link1, link2, link3, link4, link5"):
        arm.set_world(ExternalForce((1.0, 0.0, 0.0), link="link6"))
    assert arm.world == SimWorld()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"shape": "cube"}, "shape"),
        ({"radius_m": 0.0}, "radius_m"),
        ({"center_m": (0.0, float("inf"), 0.0)}, "center_m"),
        ({"normal": (0.0, 0.0, 0.0)}, "normal"),
        ({"stiffness_n_per_m": -1.0}, "stiffness_n_per_m"),
        ({"damping_ns_per_m": 1e9}, "damping_ns_per_m"),
    ],
)
def test_a_bad_obstacle_is_refused_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        Obstacle(enabled=True, **kwargs)  # type: ignore[arg-type]


def test_the_obstacle_is_part_of_the_world_and_crosses_to_the_control_process() -> None:
    ob = Obstacle(enabled=True, shape="plane", point_m=(0.1, 0.2, -0.3), normal=(0.0, 0.5, 0.0), radius_m=0.2)
    assert ob.normal == (0.0, 1.0, 0.0)
    world = with_command(SimWorld(), ob)
    assert world.obstacle == ob and with_command(world, Obstacle()).obstacle == Obstacle()
    assert COMMAND_TYPES[-1] is Obstacle
    push = ExternalForce((1.0, -2.0, 3.0), start_s=0.5, duration_s=1.0, link="link4", point_m=(0.01, 0.02, 0.03))
    for cmd in (ob, push, ExternalForce((1.0, 0.0, 0.0))):
        assert decode_command(encode_command(cmd)) == cmd  # type: ignore[arg-type]
    full = SimWorld(force=push, obstacle=ob)
    assert len(codec.encode(full)) <= N_WORLD and codec.decode(SimWorld, codec.encode(full)) == full
    assert len(codec.encode(push)) == len(codec.encode(ExternalForce(duration_s=1.0)))  # the link: always 1 number
    bad = codec.encode(push)
    bad[6] = 9.0  # the link's index (after force 3, start 1, duration 2) past link8
    with pytest.raises(ValueError, match="index"):
        codec.decode(ExternalForce, bad)


def test_the_link_contacts_in_the_kernels_periods_are_the_python_periods_bit_for_bit() -> None:
    """The link push and the obstacle act through the Python contact callback from the C period kernel: the same
    reads, bit for bit, as the periods in Python (``_follow_reference``, ``_integrate_reference``), through a quick
    stop too (whose sub-steps take the callback as well)."""
    arms = [SimArm(DESC, seed=3) for _ in range(2)]
    ref = arms[1]._physics
    ref._follow = ref._follow_reference  # type: ignore[method-assign]
    ref._integrate = ref._integrate_reference  # type: ignore[method-assign]
    a, b, across = forearm()
    sphere = Obstacle(enabled=True, center_m=tuple((a + b) / 2 + across * 0.08), radius_m=0.05)  # type: ignore[arg-type]
    push = ExternalForce((0.0, 30.0, -20.0), start_s=0.05, duration_s=0.1, link="link3", point_m=POINT)
    script: dict[int, ExternalForce | Obstacle] = {10: push, 40: sphere, 200: Obstacle()}
    for arm in arms:
        arm.enable()
    touched = 0
    for k in range(260):
        for arm in arms:
            if k in script:
                arm.set_world(script[k])
            if k == 150:
                arm.stop()
            arm.command(HOME + 0.03 * np.sin(2.0 * np.pi * 3.0 * k * 0.001))
        ra, rb = (arm.read() for arm in arms)
        for name in ("q_rad", "dq_rad_s", "current_a"):
            assert getattr(ra, name).tobytes() == getattr(rb, name).tobytes(), f"tick {k}: {name}"
        assert arms[0].link_contacts() == arms[1].link_contacts(), f"tick {k}"
        touched += bool(arms[0].link_contacts())
    assert touched > 100


# --- REST ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def srv() -> Iterator[Served]:
    with serve(lease_timeout_s=30.0) as s:
        yield s


def test_rest_takes_a_push_on_a_link_and_the_obstacle(srv: Served) -> None:
    H = srv.auth(srv.acquire("link-tester", force=True))
    put = srv.client.put
    assert put("/api/sim/external_force", json={"force_n": [0, 0, -40], "link": "link3", "point_m": [0.1, 0, 0]},
               headers=H).status_code == 200  # fmt: skip
    sim = srv.runtime.arm
    assert isinstance(sim, SimArm) and sim.world.force == ExternalForce(
        (0.0, 0.0, -40.0), start_s=sim.world.force.start_s, link="link3", point_m=(0.1, 0.0, 0.0)
    )
    body = {"shape": "sphere", "center_m": [0.4, 0.0, 0.0], "radius_m": 0.05}
    assert put("/api/sim/obstacle", json=body, headers=H).status_code == 200
    assert sim.world.obstacle == Obstacle(enabled=True, center_m=(0.4, 0.0, 0.0), radius_m=0.05)
    plane = {"shape": "plane", "point_m": [0, 0, -0.3], "normal": [0, 0, -0.5], "stiffness_n_per_m": 2000}
    assert put("/api/sim/obstacle", json=plane, headers=H).status_code == 200
    assert sim.world.obstacle.normal == (0.0, 0.0, -1.0) and sim.world.obstacle.shape == "plane"
    assert put("/api/sim/obstacle", json={"enabled": False}, headers=H).status_code == 200
    assert put("/api/sim/external_force", json={"force_n": [0, 0, 0]}, headers=H).status_code == 200
    assert srv.client.put("/api/sim/obstacle", json=body).status_code == 401  # the token, as the wall's route


@pytest.mark.parametrize(
    ("route", "body", "field"),
    [
        ("external_force", {"force_n": [1, 0, 0], "link": "link6"}, "link"),  # beyond this arm's five joints
        ("external_force", {"force_n": [1, 0, 0], "link": "elbow"}, "link"),
        ("external_force", {"force_n": [1, 0, 0], "link": "link2", "point_m": [0, 9, 0]}, "point_m"),
        ("external_force", {"force_n": [1, 0, 0], "point_m": [0.1, 0, 0]}, "point_m"),  # a point needs a link
        ("obstacle", {"shape": "cube"}, "shape"),
        ("obstacle", {"radius_m": 0.0}, "radius_m"),
        ("obstacle", {"normal": [0, 0, 0]}, "normal"),
        ("obstacle", {"center_m": [0, 0]}, "center_m"),
    ],
)
def test_rest_refuses_a_bad_link_push_or_obstacle_naming_the_field(
    srv: Served, route: str, body: dict[str, object], field: str
) -> None:
    H = srv.auth(srv.acquire("link-tester", force=True))
    before = srv.runtime.arm.world  # type: ignore[attr-defined]
    r = srv.client.put(f"/api/sim/{route}", json=body, headers=H)
    assert r.status_code == 422 and field in r.json()["detail"][0]["loc"], r.text
    assert srv.runtime.arm.world == before  # type: ignore[attr-defined]


def test_rest_refuses_a_non_finite_point() -> None:
    from server.console.schemas import ExternalForceBody

    with pytest.raises(ValueError, match="point_m"):
        ExternalForceBody.model_validate_json('{"force_n": [1, 0, 0], "link": "link2", "point_m": [NaN, 0, 0]}')
