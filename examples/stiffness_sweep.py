"""Stiffness sweep (thesis figures 4.4-4.6): hang a payload at the simulated hand in hold, per stiffness K,
and compare the settled sag with F/K. Start a console (``make run``), then:

    WPCONSOLE_TOKEN=<token> python examples/stiffness_sweep.py [--url URL] [--stiffness 200,1000,5000,40000] [--out DIR]

Prints a markdown table; the whole sweep is recorded and downloaded into DIR (default: here).
"""

import argparse
import math

from wpconsole_client import Console

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("--url", help="default: $WPCONSOLE_URL or http://127.0.0.1:8000 (token: $WPCONSOLE_TOKEN)")
ap.add_argument("--stiffness", default="200,1000,5000,20000,40000", help="comma-separated K [N/m]")
ap.add_argument("--payload-kg", type=float, default=3.11)  # the thesis' payload
ap.add_argument("--out", default=".", help="where the recording is downloaded")
args = ap.parse_args()
M_KG, FORCE_N = 2.0, args.payload_kg * 9.81  # virtual mass; the payload's weight

print("| K [N/m] | sag [mm] | F/K [mm] | error [%] |\n|---:|---:|---:|---:|")
with Console(args.url) as console:
    with console.control(owner="stiffness-sweep") as arm, arm.record("sweep") as rec:
        arm.reset()
        arm.enable()
        arm.mode("hold")
        for k in (float(k) for k in args.stiffness.split(",")):
            arm.sim_payload(0.0)
            arm.gains(stiffness_n_per_m=k, damping_ns_per_m=2.0 * math.sqrt(M_KG * k), mass_kg=M_KG)  # critical
            z0 = arm.settle().ee_position_m[2]
            arm.sim_payload(args.payload_kg)
            z1 = arm.settle().ee_position_m[2]
            sag, expected = z0 - z1, FORCE_N / k
            print(f"| {k:.0f} | {sag * 1e3:.3f} | {expected * 1e3:.3f} | {100.0 * (sag / expected - 1.0):+.1f} |")
        arm.sim_payload(0.0)
    print(f"\nrecording: {rec.download(args.out)}")
