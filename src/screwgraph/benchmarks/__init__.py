"""Benchmarks: each prints a table and writes JSON (estimator latency, closed-loop real-time factor, vision).

May import anything below the CLI; the numbers quoted in docs/ come from these commands.
"""
