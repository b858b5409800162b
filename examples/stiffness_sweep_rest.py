"""A stiffness sweep driven through the console's REST API, as a user's overnight script would run it.

Start the console first (``make run`` or ``wpconsole serve``), then:

    WPCONSOLE_TOKEN=<token printed by serve> python examples/stiffness_sweep_rest.py \
        [--url http://127.0.0.1:8000] [--stiffness 200,1000,5000,40000] [--payload-kg 3.11] [--record]

For each stiffness K: hold mode, K on all axes (critically damped), no payload, settle, put the payload on the simulated
hand, wait until the hand settles, and compare the vertical sag with F/K (F = m g). Prints a markdown
table; exits 1 if the arm faulted. Uses only ``httpx`` and the documented endpoints.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import httpx

G_M_S2 = 9.81
MASS_KG = 5.0  # virtual mass of the admittance


class Console:
    def __init__(self, url: str, token: str) -> None:
        self.http = httpx.Client(base_url=url, timeout=10.0)
        self.headers = {"Authorization": f"Bearer {token}"}

    def call(self, method: str, path: str, body: dict | None = None) -> dict:  # type: ignore[type-arg]
        r = self.http.request(method, path, json=body, headers=self.headers)
        if r.status_code != 200:
            raise SystemExit(f"{method} {path}: HTTP {r.status_code}: {r.text}")
        return r.json()  # type: ignore[no-any-return]

    def acquire(self, owner: str) -> None:
        lease = self.call("POST", "/api/control/acquire", {"owner": owner})["lease"]
        self.headers["X-Control-Lease"] = lease

    def state(self) -> dict:  # type: ignore[type-arg]
        return self.call("GET", "/api/state")

    def settle(self, tol_m: float = 2e-5, timeout_s: float = 60.0) -> float:
        """Wait until the hand's z stops moving (within ``tol_m`` over 0.3 s); returns z [m]."""
        deadline = time.monotonic() + timeout_s
        z = self.state()["ee_position_m"][2]
        while time.monotonic() < deadline:
            time.sleep(0.3)
            self.call("POST", "/api/control/renew")  # keep the lease alive while waiting
            st = self.state()
            if st["faults"]:
                raise SystemExit(f"the arm faulted: {st['faults']}")
            z_new = st["ee_position_m"][2]
            if abs(z_new - z) < tol_m:
                return float(z_new)
            z = z_new
        raise SystemExit("the hand did not settle")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8000")
    ap.add_argument("--token", default=os.environ.get("WPCONSOLE_TOKEN"), help="default: $WPCONSOLE_TOKEN")
    ap.add_argument("--stiffness", default="200,1000,5000,20000,40000", help="comma-separated K [N/m]")
    ap.add_argument("--payload-kg", type=float, default=3.11)
    ap.add_argument("--record", action="store_true", help="record the sweep (MCAP) on the server")
    args = ap.parse_args()
    if not args.token:
        ap.error("the operator token is needed: --token or WPCONSOLE_TOKEN")
    try:
        stiffness = [float(k) for k in args.stiffness.split(",") if k.strip()]
    except ValueError:
        ap.error(f"--stiffness must be comma-separated numbers, got {args.stiffness!r}")

    c = Console(args.url, args.token)
    if not c.call("GET", "/api/config")["simulated"]:
        raise SystemExit("this sweep puts a simulated payload on the hand: it needs a simulated backend")
    c.acquire("stiffness-sweep")
    rec_id = c.call("POST", "/api/recordings", {"name": "stiffness-sweep"})["id"] if args.record else None
    c.call("POST", "/api/reset")
    c.call("POST", "/api/enable")
    c.call("PUT", "/api/mode", {"mode": "hold"})
    force_n = args.payload_kg * G_M_S2
    rows = []
    try:
        for k in stiffness:
            c.call("PUT", "/api/sim/payload", {"mass_kg": 0.0})
            d = 2.0 * math.sqrt(MASS_KG * k)  # critically damped: settles in a few M/D
            c.call(
                "PUT",
                "/api/gains",
                {"stiffness_n_per_m": [k] * 3, "damping_ns_per_m": [d] * 3, "mass_kg": [MASS_KG] * 3},
            )
            z0 = c.settle()
            c.call("PUT", "/api/sim/payload", {"mass_kg": args.payload_kg})
            z1 = c.settle()
            sag = z0 - z1
            expected = force_n / k
            rows.append((k, force_n, sag, expected, 100.0 * (sag / expected - 1.0)))
            print(f"K = {k:8.0f} N/m: sag {sag * 1e3:8.3f} mm (F/K {expected * 1e3:8.3f} mm)", file=sys.stderr)
    finally:
        c.call("PUT", "/api/sim/payload", {"mass_kg": 0.0})
        c.call("POST", "/api/disable")
        if rec_id:
            c.call("POST", f"/api/recordings/{rec_id}/stop")
        c.call("POST", "/api/control/release")
    print("| K [N/m] | load F [N] | sag [mm] | F/K [mm] | error [%] |")
    print("|---:|---:|---:|---:|---:|")
    for k, f, sag, expected, err in rows:
        print(f"| {k:.0f} | {f:.2f} | {sag * 1e3:.3f} | {expected * 1e3:.3f} | {err:+.1f} |")
    if rec_id:
        print(f"\nrecording: {args.url}/api/recordings/{rec_id}.mcap")
    return 0


if __name__ == "__main__":
    sys.exit(main())
