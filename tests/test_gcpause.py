"""The runtime's garbage-collector measures (passive_haptics/graph/gcpause.py)."""

import gc

from passive_haptics.graph.gcpause import GcPauses, freeze_setup_heap


def test_pauses_count_full_collections_and_keep_the_longest():
    pauses = GcPauses().start()
    try:
        assert pauses.counters() == {}
        gc.collect()
        gc.collect(0)
    finally:
        pauses.stop()
    assert pauses.full_collections == 1
    assert pauses.max_pause_ns >= pauses.max_full_pause_ns > 0
    c = pauses.counters()
    assert c["gc_full_collections"] == 1 and c["gc_max_pause_us"] == pauses.max_pause_ns // 1000
    gc.collect()  # stopped: no longer counted
    assert pauses.full_collections == 1 and pauses._on_gc not in gc.callbacks


def test_a_frozen_heap_is_not_traversed_by_a_full_collection():
    class Cycle:
        pass

    def cycles(n):
        out = []
        for _ in range(n):
            a, b = Cycle(), Cycle()
            a.b, b.a = b, a
            out.append(a)
        return out

    kept = cycles(20_000)  # alive at setup: frozen
    try:
        frozen = freeze_setup_heap()
        # frozen objects are only ever freed (another thread of the test worker may drop some meanwhile: 4 of
        # 388,595 once in CI), never added without another freeze
        assert frozen >= 40_000 and frozen - 1_000 <= gc.get_freeze_count() <= frozen
        tracked_after = len(gc.get_objects())
        assert tracked_after < frozen  # what a full collection now traverses
        del kept
        garbage = cycles(100)  # created after the freeze: still collected
        del garbage
        assert gc.collect() >= 200
    finally:
        gc.unfreeze()
