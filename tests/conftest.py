import os
import sys

from hypothesis import settings

sys.path.insert(0, os.path.dirname(__file__))

# `make test` (and CI) runs the property tests on a fixed sequence of examples, so a run's verdict does
# not depend on the draw; `make explore` draws fresh examples on every run to find what the fixed
# sequence misses (what it finds becomes an explicit @example case or an input check).
settings.register_profile("fixed", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
