"""Benchmarks of usm-dyn: ``python -m benchmarks`` (``make bench``) writes ``benchmarks/results.md``.

Every number in one results file comes from one run on one machine; quote
the ratios, which are robust on a shared machine, rather than the times.
"""
