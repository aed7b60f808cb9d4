"""Build the plant Diagram (model + ground contact) and let the unactuated model go for a second.

    python systems/simulate_passive.py [--subject 1] [--duration 1.0] [--locked] [--plot FILE]

It collapses: every joint is free and nothing holds it. With --locked, the joints are locked
in the standing pose and the model stands on its shoe springs, the ground carrying its weight.
"""

import argparse
import sys

from hzd_drake.contact_plant import simulate_passive
from hzd_drake.subject import reference_subject


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subject", type=int, default=1)
    parser.add_argument("--duration", type=float, default=1.0)
    parser.add_argument("--locked", action="store_true", help="lock the joints in the standing pose")
    parser.add_argument("--plot", help="write a plot of hip height and ground force to this file")
    args = parser.parse_args(argv)
    run = simulate_passive(reference_subject(args.subject), args.duration, args.locked)
    print(f"hip height {run.hip_height[0]:.3f} m -> {run.hip_height[-1]:.3f} m after {run.times[-1]:.2f} s")
    print(f"vertical ground force {run.ground_force[-1]:.1f} N, weight {run.weight:.1f} N")
    print("it FELL" if run.fell else "it STANDS on its feet")
    if args.plot:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6, 4))
        top, bottom = fig.subplots(2, 1, sharex=True)
        top.plot(run.times, run.hip_height)
        top.set_ylabel("hip height (m)")
        bottom.plot(run.times, run.ground_force / run.weight)
        bottom.axhline(1.0, color="k", lw=0.5, ls=":")
        bottom.set_ylabel("ground force / weight")
        bottom.set_xlabel("time (s)")
        top.set_title(("locked" if args.locked else "unactuated") + (" — fell" if run.fell else " — stands"))
        fig.tight_layout()
        fig.savefig(args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
