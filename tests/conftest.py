import os
import subprocess
import sys

import pytest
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
# `make check-min`: the lowest versions of the dependencies, where the question is whether the code runs on them,
# not what the fixed sequence finds (make test asks that): ten of its examples per property
settings.register_profile("min", derandomize=True, print_blob=True, deadline=None, max_examples=10)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fixed"))

# `make test` hands whole files to two workers (--dist loadfile --no-loadscope-reorder) in the order collected:
# the longest first, so that no long file starts last while the other worker has nothing left (longest
# processing time first). These are the slowest files, longest first, as measured with --durations; the others
# follow them in their usual order. A file much slower than the last one named here belongs in this list.
SLOWEST_FIRST = (
    "test_can_process.py", "test_virtual_wall_process.py", "test_replan_process.py", "test_graph_process.py",
    "test_logger_load_process.py", "test_sweep.py", "test_designs_process.py", "test_replay_process.py",
    "test_packaging.py", "test_faults_can_bus.py", "test_faults_processes.py", "test_inproc.py", "test_doc_figures.py",
    "test_topic_pub_curve.py", "test_foxglove_process.py", "test_can_codec.py", "test_two_host_curve.py",
    "test_cli_habits.py", "test_launch_errors.py", "test_topic_pub_info.py", "test_graph_client.py",
    "test_brake_supervision_process.py", "test_mcaplog.py", "test_device_dynamics.py",
    # this round's slow files, early too: run last, each one kept one worker busy after the other had finished
    "test_container.py", "test_container_process.py", "test_fivebar_device.py", "test_scene_loss_process.py",
    "test_report_namespaces.py", "test_launch_plots.py", "test_fivebar_cli.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOWEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOWEST_FIRST)))  # stable: a file's tests in order


# `make check-min` runs the tests that start no process, on the lowest versions of the dependencies: there, a test
# that starts one (a `phd` command, a graph) is skipped at its first subprocess, whatever its marks say, so that the
# check stays the library's own calls and does not run the process tests a second time (`make test` runs them).
NO_PROCESS_ENV = "PHD_TESTS_START_NO_PROCESS"


@pytest.fixture(autouse=True, scope="session")
def _no_process_where_asked():
    if not os.environ.get(NO_PROCESS_ENV):
        yield
        return

    def refuse(self, *args, **kwargs):
        pytest.skip(f"starts a process ({NO_PROCESS_ENV} is set: make check-min)")

    started = subprocess.Popen.__init__
    subprocess.Popen.__init__ = refuse
    try:
        yield
    finally:
        subprocess.Popen.__init__ = started
