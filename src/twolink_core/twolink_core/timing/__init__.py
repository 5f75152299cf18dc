"""Time in the graph: the loop's rates in integer nanoseconds (:mod:`.rates`), the plant's
and the bridge's pacing state machines (:mod:`.pacing`) and the realtime figures the nodes
keep (:mod:`.loopstats`). May import only the base modules."""
