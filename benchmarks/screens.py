"""Per-epoch CPU cost of range preparation's causal screens (in every run's hot path): the stale screen
(model/stale.py) and the replay screen (model/replay.py), as `uwb localize` runs them: chunks of 4096 epochs
(a file, localize/localizer.CHUNK) and one epoch at a time (a live pipe).

    python benchmarks/screens.py            # a one-hour 10 Hz log, 4 and 8 anchors, median of 5 interleaved runs

The log: a seeded random walk with 0.1 m noise in mm (no repeats: the cost of the common case), one tag.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from uwbcli.model.replay import ReplayScreen
from uwbcli.model.stale import StaleScreen

EPOCHS = 36_000
CHUNK = 4096
LIVE = 3_000  # epochs timed one at a time


def _log(m: int) -> tuple[list[str], np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    t = 1.0e9 + 0.1 * np.arange(EPOCHS)
    walk = np.cumsum(rng.normal(0.0, 0.05, (EPOCHS, 1)), axis=0)
    return ["T0"] * EPOCHS, t, np.round(5.0 + walk + rng.normal(0.0, 0.1, (EPOCHS, m)), 3)


def _chunked(name: str, tags: list[str], t: np.ndarray, r: np.ndarray) -> float:
    screen = ReplayScreen() if name == "replay" else StaleScreen()
    start = time.process_time()
    for a in range(0, EPOCHS, CHUNK):
        if name == "replay":
            screen.screen(tags[a:a + CHUNK], t[a:a + CHUNK], r[a:a + CHUNK])  # type: ignore[call-arg]
        else:
            screen.screen(tags[a:a + CHUNK], r[a:a + CHUNK])  # type: ignore[call-arg]
    return (time.process_time() - start) / EPOCHS * 1e6


def _live(name: str, tags: list[str], t: np.ndarray, r: np.ndarray) -> float:
    screen = ReplayScreen() if name == "replay" else StaleScreen()
    start = time.process_time()
    for a in range(LIVE):
        if name == "replay":
            screen.screen(tags[a:a + 1], t[a:a + 1], r[a:a + 1])  # type: ignore[call-arg]
        else:
            screen.screen(tags[a:a + 1], r[a:a + 1])  # type: ignore[call-arg]
    return (time.process_time() - start) / LIVE * 1e6


def main() -> None:
    print("screen  anchors  chunked us/epoch  live us/epoch")
    for m in (4, 8):
        log = _log(m)
        runs: dict[str, list[tuple[float, float]]] = {"stale": [], "replay": []}
        for _ in range(5):  # interleaved: a busy machine slows both alike
            for name in runs:
                runs[name].append((_chunked(name, *log), _live(name, *log)))
        for name, values in runs.items():
            print(f"{name:6s}  {m:7d}  {statistics.median(v[0] for v in values):16.3f}  "
                  f"{statistics.median(v[1] for v in values):13.1f}")


if __name__ == "__main__":
    main()
