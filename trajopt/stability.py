"""Stability certificate of a gait on the exact hybrid model (``hzd_drake.stability``): the
fixed-point error of the step-to-step return map and the eigenvalues of its Jacobian.

    python trajopt/stability.py [--subject 1] [--gait FILE | --human-data-gait] [--json]
"""

import argparse
import json
import sys

from hzd_drake.subject import reference_subject


def load_gait(subject_number: int, path: str | None):
    """The gait file (checked against the subject's model), or the subject's shipped gait."""
    from hzd_drake.gait import Gait, GaitFileError, load_shipped_gait

    try:
        return Gait.load(path, subject=reference_subject(subject_number)) if path else load_shipped_gait(subject_number)
    except GaitFileError as error:
        raise LookupError(str(error)) from None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subject", type=int, default=1, help="reference subject (1 or 2)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--gait", help="gait file (default: the subject's shipped gait)")
    source.add_argument("--human-data-gait", action="store_true",
                        help="the human-data stand-in gait (not a periodic orbit: expect a reported failure)")
    parser.add_argument("--epsilon", type=float, help="output-zeroing gain scale ε, s (default: the gait's)")
    parser.add_argument("--accuracy", type=float, default=1e-8, help="integrator accuracy")
    parser.add_argument("--fd-step", type=float, default=1e-4, help="central-difference step")
    parser.add_argument("--newton-steps", type=int, default=2, help="chord-Newton refinement steps")
    parser.add_argument("--fd-check", action="store_true", help="also a 10x larger step (doubles the cost)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON last")
    args = parser.parse_args(argv)

    from hzd_drake.stability import certify

    subject = reference_subject(args.subject)
    if args.human_data_gait:
        from hzd_drake import human_data as hd
        from hzd_drake.controllers.gait import human_data_gait

        gait = human_data_gait(subject, hd.subject_data(args.subject))
    else:
        try:
            gait = load_gait(args.subject, args.gait)
        except LookupError as error:
            parser.exit(2, f"error: {error}\n")
    report = certify(subject, gait, epsilon=args.epsilon, accuracy=args.accuracy, fd_step=args.fd_step,
                     newton_steps=args.newton_steps, check_fd_step=args.fd_check)
    if report.failure:
        print(f"no certificate: {report.failure}")
    else:
        print(f"fixed-point error at the gait's state {report.fixed_point_error:.3e}; "
              f"after refinement {report.refined_fixed_point_error}")
        print("|eigenvalues| " + " ".join(f"{x:.4f}" for x in report.poincare_eigenvalues_abs))
        print(f"stable: {report.stable}; cycle {report.cycle_time_s:.4f} s; wall {report.wall_time_s:.1f} s")
    print("peak |u| N·m: " + ", ".join(f"{k} {v:.1f}" for k, v in report.peak_torque_nm.items()))
    if args.json:
        print(json.dumps(report.to_json()))
    return 0 if report.stable else 1  # 2: bad input (argparse's convention)


if __name__ == "__main__":
    sys.exit(main())
