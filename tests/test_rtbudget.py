"""The realtime budget without processes: the kernel's figures read from files, the FIFO share over a window,
who is demoted first; and the launcher's helpers on this process."""

import math
import os

import pytest

from passive_haptics.graph.rtbudget import RealtimeBudget, fair_server_share, is_fifo, kernel_budget_cores, process_cpu_s


def kernel(tmp_path, runtime, period):
    (tmp_path / "sched_rt_runtime_us").write_text(f"{runtime}\n")
    (tmp_path / "sched_rt_period_us").write_text(f"{period}\n")
    return str(tmp_path)


def test_budget_is_cores_times_runtime_over_period(tmp_path):
    assert kernel_budget_cores(kernel(tmp_path, 950000, 1000000), cpus=2, fair_share=0.0) == pytest.approx(1.9)
    assert kernel_budget_cores(kernel(tmp_path, -1, 1000000), cpus=2, fair_share=0.0) == math.inf  # throttling off
    assert kernel_budget_cores(kernel(tmp_path, 1000000, 1000000), cpus=2, fair_share=0.0) == math.inf
    assert kernel_budget_cores(str(tmp_path / "missing"), cpus=2, fair_share=0.0) == math.inf


def test_the_fair_server_limits_fifo_time_whatever_the_rt_budget_says(tmp_path):
    # Linux >= 6.12 stops a CPU's FIFO tasks for 50 ms of every second when they leave normal tasks nothing: a
    # busy FIFO process lost 54 ms every 1.00 s on Linux 7.3 with sched_rt_runtime_us = period
    # (benchmarks/bench_wakeup.py --busy)
    assert kernel_budget_cores(kernel(tmp_path, 1000000, 1000000), cpus=2, fair_share=0.05) == pytest.approx(1.9)
    assert kernel_budget_cores(kernel(tmp_path, -1, 1000000), cpus=2, fair_share=0.05) == pytest.approx(1.9)
    assert kernel_budget_cores(kernel(tmp_path, 900000, 1000000), cpus=2, fair_share=0.05) == pytest.approx(1.8)
    assert kernel_budget_cores(str(tmp_path / "missing"), cpus=2, fair_share=0.05) == pytest.approx(1.9)


def test_the_fair_servers_share_is_read_from_debugfs_else_known_from_the_kernel_release(tmp_path):
    for cpu, runtime_ns in (("cpu0", 50_000_000), ("cpu1", 100_000_000)):
        (tmp_path / cpu).mkdir()
        (tmp_path / cpu / "runtime").write_text(f"{runtime_ns}\n")
        (tmp_path / cpu / "period").write_text("1000000000\n")
    assert fair_server_share(str(tmp_path), release="7.3.0") == pytest.approx(0.1)  # the largest over the CPUs
    missing = str(tmp_path / "not_mounted")
    assert fair_server_share(missing, release="7.3.0-fc-v793") == pytest.approx(0.05)
    assert fair_server_share(missing, release="6.12.0") == pytest.approx(0.05)
    assert fair_server_share(missing, release="6.11.9") == 0.0
    assert fair_server_share(missing, release="5.15.0-100-generic") == 0.0


def test_within_the_limit_nobody_is_demoted_and_samples_wait_for_the_window():
    b = RealtimeBudget(1.9, limit_fraction=0.75, window_s=1.0)
    assert b.sample(0.0, {"brake": (50, 0.0), "logger": (10, 0.0)}) is None  # the window starts
    assert b.sample(0.5, {"brake": (50, 0.3), "logger": (10, 0.3)}) is None  # not a window yet
    share = b.sample(1.0, {"brake": (50, 0.6), "logger": (10, 0.6)})
    assert share.cores == pytest.approx(1.2) and share.demote is None


def test_over_the_limit_the_lowest_priority_then_the_busiest_is_demoted():
    b = RealtimeBudget(1.9, limit_fraction=0.75, window_s=1.0)
    b.sample(0.0, {"can_server": (50, 0.0), "brake": (50, 0.0), "logger": (10, 0.0)})
    share = b.sample(1.0, {"can_server": (50, 0.5), "brake": (50, 0.4), "logger": (10, 0.6)})
    assert share.cores == pytest.approx(1.5) and share.demote == "logger"  # 1.5 > 0.75 × 1.9
    share = b.sample(2.0, {"can_server": (50, 1.3), "brake": (50, 1.1)})  # the logger gone from the FIFO set
    assert share.cores == pytest.approx(1.5) and share.demote is None and share.over  # the chain keeps its priority
    assert b.peak_cores == pytest.approx(1.5)


def test_among_helpers_the_busiest_goes_first():
    b = RealtimeBudget(1.9, limit_fraction=0.75, window_s=1.0)
    b.sample(0.0, {"chain": (50, 0.0), "logger": (10, 0.0), "viz": (10, 0.0)})
    assert b.sample(1.0, {"chain": (50, 1.0), "logger": (10, 0.2), "viz": (10, 0.4)}).demote == "viz"


def test_this_process_cpu_time_and_scheduler():
    assert process_cpu_s(os.getpid()) >= 0.0 and process_cpu_s(2**22 + 12345) is None
    assert not is_fifo(os.getpid())
