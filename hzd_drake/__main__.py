import sys

from hzd_drake.cli import main

if __name__ == "__main__":  # also imported by worker processes (``stability.certify(workers=...)``)
    sys.exit(main())
