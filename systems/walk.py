"""Closed-loop walking (DESIGN §1): station + prosthesis controller + human controller, started
on the gait's rhs state; prints steps, fall, realtime factor and the prosthesis tracking RMSE.

    python systems/walk.py [--subject 1] [--controller sensor|no-sensor|pd] [--duration 2]
                           [--gait-v-hip] [--at-rest] [--meshcat-html FILE]

The gait is the shipped optimized HZD gait when ``hzd_drake.gait`` provides one; otherwise the
human-data gait (not an HZD gait: expect a fall), and the output says so.
"""

import argparse
import json
import sys

from hzd_drake import human_data as hd
from hzd_drake.closed_loop import build_closed_loop, gait_state, simulate
from hzd_drake.controllers import CONTROLLER_MODES, human_data_gait
from hzd_drake.subject import reference_subject


def best_gait(subject, number: int):
    """(gait, description): the shipped HZD gait if there is one, else the human-data gait."""
    try:
        from hzd_drake.gait import load_shipped_gait
        return load_shipped_gait(number), "shipped HZD gait"
    except (FileNotFoundError, ValueError) as error:
        return human_data_gait(subject, hd.subject_data(number)), f"human-data gait (no shipped HZD gait: {error})"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subject", type=int, default=1)
    parser.add_argument("--controller", choices=CONTROLLER_MODES, default="sensor")
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--gait-v-hip", action="store_true",
                        help="give the prosthesis the gait's v_hip instead of the paper's v_hip = 0")
    parser.add_argument("--at-rest", action="store_true", help="start with zero velocity")
    parser.add_argument("--meshcat-html", help="write a Meshcat recording to this HTML file")
    args = parser.parse_args(argv)
    subject = reference_subject(args.subject)
    gait, description = best_gait(subject, args.subject)
    print(f"gait: {description}")
    meshcat = None
    if args.meshcat_html:
        from pydrake.geometry import Meshcat
        meshcat = Meshcat()
    loop = build_closed_loop(subject, gait, args.controller, meshcat=meshcat,
                             prosthesis_v_hip=None if args.gait_v_hip else 0.0)
    if meshcat is not None:
        meshcat.StartRecording()
    result = simulate(loop, args.duration, initial_state=gait_state(loop.model, gait, at_rest=args.at_rest))
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
        with open(args.meshcat_html, "w") as f:
            f.write(meshcat.StaticHtml())
    summary = result.summary()
    print(f"simulated {summary['sim_time']:.3f} s of {args.duration} s, steps completed {summary['steps_completed']}, "
          f"domains entered {summary['domains_entered']}")
    print(f"fell: {summary['fell']}" + (f" ({summary['fall_reason']})" if summary["fell"] else ""))
    print(f"realtime factor {summary['realtime_factor']:.2f}")
    print(f"prosthesis RMSE vs desired: knee {summary['knee_rmse_rad']:.4f} rad, ankle {summary['ankle_rmse_rad']:.4f} rad")
    print(json.dumps({**summary, "gait": description, "controller": args.controller}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
