"""CPU burners for the test suite (``VT_TEST_LOAD=N``): the one implementation is ``benchmarks/_load.py``,
shared with ``benchmarks/bench_verdicts.py``."""

from benchmarks._load import load_level, start_burners, stop_burners  # noqa: F401
