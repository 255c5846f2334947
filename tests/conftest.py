import os
import sys

from hypothesis import Phase, settings

sys.path.insert(0, os.path.dirname(__file__))

# `make test` (and CI) runs the property tests on a fixed sequence of examples, so a run's verdict does
# not depend on the draw; `make explore` draws fresh examples on every run to find what the fixed
# sequence misses (what it finds becomes an explicit @example case or an input check).
settings.register_profile("fixed", derandomize=True, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
# `make mutate`: the fixed sequence, and a failure is enough (no shrinking: a killed mutant need not be explained)
settings.register_profile("mutate", derandomize=True, database=None,
                          phases=[Phase.explicit, Phase.reuse, Phase.generate])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))
