"""Teach a path in follow and replay it compliantly, watching the replay with reads only (the client keeps
the control lock's lease alive meanwhile). On the simulated arm three pushes of the hand stand in for a
person's; on the real arm, guide the hand yourself for ``--teach-s`` seconds. Start a console, then:

    WPCONSOLE_TOKEN=<token> python examples/teach_and_replay.py [--url URL] [--speed 0.5] [--teach-s 5]

Prints the replay's progress and how far the hand came from the taught path [mm].
"""

import argparse
import math

from wpconsole_client import Console

PUSHES_N = ((-8.0, 0.0, 0.0), (0.0, 8.0, 0.0), (0.0, 0.0, 8.0))  # 0.5 s each, the simulated arm's teacher
ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--url", help="default: $WPCONSOLE_URL or http://127.0.0.1:8000 (token: $WPCONSOLE_TOKEN)")
ap.add_argument("--name", default="three pushes")
ap.add_argument("--speed", type=float, default=0.5, help="the taught timing's factor, 0.1-2")
ap.add_argument("--teach-s", type=float, default=5.0, help="how long to guide the real arm")
args = ap.parse_args()


def after(arm: Console, dt_s: float) -> None:
    """Wait ``dt_s`` of the loop's time."""
    t0 = arm.state().t_s or 0.0
    arm.wait_until(lambda s: (s.t_s or 0.0) >= t0 + dt_s, timeout_s=dt_s + 30.0)


with Console(args.url) as console, console.control(owner="teach-and-replay") as arm:
    arm.reset()
    arm.enable()
    arm.mode("follow")
    arm.teach_start(args.name)
    if arm.config().simulated:
        for force_n in PUSHES_N:
            arm.sim_force(force_n, duration_s=0.5)
            after(arm, 0.65)  # the push, then follow coasts to rest
    else:
        print(f"guide the hand for {args.teach_s:g} s")
        after(arm, args.teach_s)
    path = arm.teach_stop()
    taught = arm.taught_path(path.id).position_m
    print(f"taught {path.name!r} ({path.id}): {path.samples} samples over {path.duration_s:.2f} s")
    arm.mode("hold")
    arm.replay(path.id, speed=args.speed)
    farthest_m, shown = 0.0, ("", -1)
    with arm.stream(rate_hz=20) as states:
        for st in states:
            if st.replay is None:
                break
            if st.replay.phase == "path" and None not in st.ee_position_m:
                farthest_m = max(farthest_m, min(math.dist(st.ee_position_m, p) for p in taught))  # type: ignore[arg-type]
            if (st.replay.phase, int(st.replay.progress * 4)) != shown:
                shown = (st.replay.phase, int(st.replay.progress * 4))
                print(f"  {st.replay.phase} {100.0 * st.replay.progress:3.0f} %")
    end = arm.state()
print(f"replayed at speed {args.speed:g}, ended in {end.mode}: farthest from the taught path {farthest_m * 1e3:.1f} mm")
