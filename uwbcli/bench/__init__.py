"""Benchmarking: `uwb bench` (accuracy against truth, time per epoch, the Cramer-Rao bound, reports)."""

# timed runs per method: --repeat is 1..MAX_REPEAT (here, not in files.py, which cli.bench would import at start-up)
MAX_REPEAT = 1000
