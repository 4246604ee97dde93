"""CPU-time accounting: the process CPU seconds spent inside chosen blocks, summed over a run.

The controller reports what its estimator calls cost (``OpeningController.estimator_cpu_s``), so that a
trial can tell the estimator's share of the real-time budget from the simulator's and the IK's, which run
in the same process between those calls. Process time, not wall time: other work on a shared machine must
not count.
"""

from __future__ import annotations

import time


class CpuStopwatch:
    """Adds the process CPU time of each ``with stopwatch:`` block to :attr:`total_s`.

    Blocks do not nest: one entered inside another restarts the outer one's measurement.
    """

    def __init__(self) -> None:
        self.total_s = 0.0
        self._start = 0.0

    def __enter__(self) -> CpuStopwatch:
        self._start = time.process_time()
        return self

    def __exit__(self, *exc_info) -> None:
        self.total_s += time.process_time() - self._start
