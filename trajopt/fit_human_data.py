"""Fit the paper's per-domain Bézier curves α^H to a subject's human gait data (§III "Human
Walking Data") and draw the fits: the seed and cost targets of the HZD gait optimization.

    python trajopt/fit_human_data.py [--subject 1] [--human-data FILE] [--degree 5] [--plot FILE]
"""

import argparse
import sys

import numpy as np

from hzd_drake.human_data import JOINTS, fit_domains, load_human_data, plot_fits, pooled_rmse, subject_data


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--subject", type=int, default=1, help="reference subject whose data set to use")
    parser.add_argument("--human-data", help="a gait CSV in the shipped format instead")
    parser.add_argument("--degree", type=int, default=5)
    parser.add_argument("--plot", help="figure file (PNG or PDF)")
    args = parser.parse_args(argv)
    data = load_human_data(args.human_data) if args.human_data else subject_data(args.subject)
    fits = fit_domains(data, degree=args.degree)
    for joint, rmse in zip(JOINTS, np.rad2deg(pooled_rmse(fits))):
        print(f"{joint:9s} fit RMSE {rmse:.3f} deg")
    if args.plot:
        for path in plot_fits(data, fits, args.plot):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
