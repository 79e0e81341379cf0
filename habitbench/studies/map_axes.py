"""The findings map's default axes (``habitbench map``): the timing readings it crosses.

Apart from :mod:`habitbench.studies.findings_map` so that the command line can show them in
``--help`` without importing the statistics (SciPy) that the map's verdicts need.
"""

from __future__ import annotations

#: every action's duration (DN, LC and PA alike), ms (State Max Duration is 100)
DURATIONS_MS = (95.0, 97.0, 99.0, 100.0, 101.0, 103.0, 105.0, 107.0)
#: the timing jitter, as a multiple of the paper preset's
JITTERS = (0.0, 1.0, 3.0)
#: every decision's charged time multiplied (``--time-scale``: a slower or faster computer)
LATENCY_SCALES = (1.0, 10.0, 100.0)
