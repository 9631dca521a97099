"""`python cluster/submit.py ...` as before: the same as `sami-ray submit ...` (`... fetch ...`: `sami-ray fetch ...`)."""

import sys

from sami_ray.cli import main

sys.argv[1:1] = [] if sys.argv[1:2] == ["fetch"] else ["submit"]
sys.exit(main())
