import sys

from hzd_drake.cli import main

sys.exit(main())
