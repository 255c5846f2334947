import os
import sys

from hypothesis import Phase, settings

sys.path.insert(0, os.path.dirname(__file__))

# `make test` (and CI) runs the property tests on a fixed sequence of examples, so a run's verdict does
# not depend on the draw; `make explore` draws fresh examples on every run to find what the fixed
# sequence misses (what it finds becomes an explicit @example case or an input check).
# No deadline in any: a per-example time limit is a timed assert, and these machines are shared (an
# example took 674 ms against the default 200 ms while the loaded suite ran; 2.7 ms on its rerun).
settings.register_profile("fixed", derandomize=True, print_blob=True, deadline=None)
settings.register_profile("explore", derandomize=False, print_blob=True, deadline=None)
# `make mutate`: the fixed sequence, and a failure is enough (no shrinking: a killed mutant need not be explained)
settings.register_profile("mutate", derandomize=True, database=None, deadline=None,
                          phases=[Phase.explicit, Phase.reuse, Phase.generate])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
