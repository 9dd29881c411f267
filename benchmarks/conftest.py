"""pytest-benchmark timings; kept out of the default test run (testpaths = tests).

Run:  python -m pytest benchmarks -m benchmark --benchmark-autosave
"""
