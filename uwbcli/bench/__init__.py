"""Benchmarking: `uwb bench` (accuracy against truth, time per epoch, the Cramer-Rao bound, reports)."""

# timed runs per method: --repeat is 1..MAX_REPEAT (here, not in files.py, which cli.bench would import at start-up)
MAX_REPEAT = 1000
MAX_GAP_S = 1e7  # --max-gap (and the API's max_gap): 0..MAX_GAP_S seconds, the CLI's bound on any duration
