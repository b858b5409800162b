"""Force against displacement from a recording (e.g. the stiffness sweep's), notebook style: the MCAP file
as pandas tables (``wpconsole_client.read_recording``), the hand force along an axis against the hand's
displacement from the admittance anchor, one colour per stiffness, with the line F = K d of the stiffness set.
Prints the stiffness the settled, loaded samples imply (median of F / d) beside the one set.

    pip install './client[data]' matplotlib
    python examples/analyze_recording.py REC.mcap [--axis z] [--out force_displacement.png]
"""

import argparse

import matplotlib

matplotlib.use("Agg")  # files only: no window needed
import matplotlib.pyplot as plt
from wpconsole_client import read_recording

ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
ap.add_argument("recording", help="an MCAP file of the console")
ap.add_argument("--axis", default="z", choices=("x", "y", "z"))
ap.add_argument("--out", default="force_displacement.png")
ap.add_argument("--still-m-s", type=float, default=1e-3, help="the hand speed below which a sample is settled")
ap.add_argument("--min-force-n", type=float, default=1.0, help="the force above which a sample is loaded")
args = ap.parse_args()

# %% The state table: every tick, indexed by the loop's time t_s (columns: see wpconsole_client.columns).
state = read_recording(args.recording).state
a = args.axis
table = state.assign(
    d_m=state[f"ee_{a}_m"] - state[f"anchor_{a}_m"],
    f_n=state[f"force_{a}_n"],
    speed_m_s=(state[[f"ee_{x}_m" for x in "xyz"]].diff() ** 2).sum(axis=1) ** 0.5 / state.index.to_series().diff(),
)

# %% One segment per stiffness set: F = K d holds for its loaded (over half its peak force) and settled samples.
fig, ax = plt.subplots(figsize=(7, 5))
print("| K set [N/m] | K from F/d [N/m] | error [%] | settled loaded samples |\n|---:|---:|---:|---:|")
for k, seg in table.groupby(f"stiffness_{a}_n_per_m"):
    still = (seg.speed_m_s < args.still_m_s) & (seg.d_m.abs() > 1e-6)
    loaded = seg[still & (seg.f_n.abs() > max(args.min_force_n, 0.5 * seg.f_n.abs().max()))]
    (dots,) = ax.plot(seg.d_m * 1e3, seg.f_n, ".", markersize=1, alpha=0.3)  # the transients between
    if len(loaded):
        k_est = float((loaded.f_n / loaded.d_m).median())
        print(f"| {k:.0f} | {k_est:.0f} | {100.0 * (k_est / k - 1.0):+.1f} | {len(loaded)} |")
        ax.plot(loaded.d_m * 1e3, loaded.f_n, "o", color=dots.get_color(), label=f"K = {k:.0f} N/m: {k_est:.0f} N/m")
        end_m = float(loaded.d_m.median()) * 1.3
        ax.plot([0.0, end_m * 1e3], [0.0, k * end_m], "--", color=dots.get_color(), linewidth=1.0)
ax.set_xlabel(f"hand displacement from the anchor along {a} [mm]")
ax.set_ylabel(f"hand force along {a} [N]")
ax.set_title("Force against displacement: settled samples (o) on F = K d (dashed)")
ax.legend(title="K set: K from F/d")
fig.tight_layout()
fig.savefig(args.out, dpi=120)
print(f"\nplot: {args.out}")
