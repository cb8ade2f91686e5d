"""jaxmrac's benchmarks: one script per question (`bench_*.py`), and `python -m benchmarks`,
which runs a curated set of them in one go (`benchmarks/suite.py`)."""
