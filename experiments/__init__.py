"""Research diagnostics: one-off measurements behind the notebook's and the results page's
findings (what a finished run's outcome space carries, where the kuka's cube ends, how a
training diverges, ...), each runnable as ``python -m experiments.NAME``. Unlike
``benchmarks/``, they measure what the method finds, not how fast the code runs.
"""
