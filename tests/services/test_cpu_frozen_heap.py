"""The frozen heap (services.cpu.freeze_heap): what was alive leaves the collector's
generations, so a full collection no longer walks it, and garbage made later is still
collected."""

from __future__ import annotations

import gc
import weakref

from services.cpu import freeze_heap


class _Cyclic:
    def __init__(self) -> None:
        self.me = self  # a reference cycle: only the cyclic collector frees it


def test_a_frozen_heap_is_out_of_the_full_collections_reach_and_later_cycles_still_go():
    keep = [{"i": i} for i in range(50_000)]  # long-lived, like a node's models and imports
    try:
        gc.collect()
        assert len(gc.get_objects(generation=2)) >= len(keep)  # a full collection walks them
        figures = freeze_heap()
        assert figures["frozen_objects"] >= len(keep)
        assert len(gc.get_objects(generation=2)) < len(keep) // 100  # and now it does not
        tracked = {id(o) for o in gc.get_objects()}
        assert not any(id(d) in tracked for d in keep[:: 1000])
        later = _Cyclic()
        gone = weakref.ref(later)
        del later
        gc.collect()
        assert gone() is None  # what the loop allocates after the freeze is still collected
    finally:
        gc.unfreeze()  # the other tests' objects go back to the collector
