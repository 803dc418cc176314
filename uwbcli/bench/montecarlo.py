"""Monte Carlo benches: the simulated scenario (``uwbcli.simulate``) regenerated per seed, every method
benched against the simulation's own truth, every figure collected per run."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

from uwbcli.bench.result import BenchResult, MonteCarloResult, Progress
from uwbcli.bench.runner import run_bench
from uwbcli.bench.stats import Scoring, Stat
from uwbcli.bench.timing import bench_names
from uwbcli.bench.truth_match import TruthSpec
from uwbcli.parallel import SEQUENTIAL, Workers, run_units

if TYPE_CHECKING:
    from uwbcli.algorithms.base import Tuning
    from uwbcli.simulate import Scenario


def bench_simulation(scn: Scenario, seed: int, methods: Sequence[str], *, log: str,
                     tolerance_s: float | None = None, tuning: Tuning | None = None, repeat: int = 1,
                     progress: Progress | None = None, smooth: bool = False,
                     scoring: Scoring = "ok") -> BenchResult:
    """Simulate ``scn`` (``uwbcli.simulate.simulate_walk``) and bench ``methods`` on it against the
    simulation's own truth (trajectory per tag, the injected channel errors)."""
    import numpy as np

    from uwbcli.io.truth import TruthTrajectory
    from uwbcli.model import RangeTable
    from uwbcli.simulate import simulate_walk

    sim = simulate_walk(scn)
    table = RangeTable.from_epochs(sim.epochs, sim.site.anchor_ids)
    tags = np.asarray(sim.truth_tag, dtype=object)
    tracks: dict[str | None, tuple[np.ndarray, np.ndarray]] = {
        g: (sim.truth_t[tags == g], sim.truth_xyz[tags == g]) for g in dict.fromkeys(sim.truth_tag)}
    truth = TruthTrajectory(source=f"simulation (seed {seed})", tracks=tracks, dim=sim.truth_xyz.shape[1],
                            rows=len(sim.truth_t))
    spec = TruthSpec(trajectory=truth, tolerance_s=tolerance_s, channels=sim.errors_table())
    return run_bench(table, sim.site, spec, methods, log=log, site_name="simulated", tuning=tuning,
                     repeat=repeat, progress=progress, smooth=smooth, scoring=scoring)


def _run_seed(scn: Scenario, seed: int, methods: Sequence[str], tuning: Tuning | None, repeat: int, smooth: bool,
              scoring: Scoring) -> tuple[list[tuple[str, dict[str, float]]], list[str]]:
    """One Monte-Carlo run (a work unit of :mod:`uwbcli.parallel`): every method's figures and the warnings."""
    result = bench_simulation(scn, seed, methods, log=f"seed {seed}", tuning=tuning, repeat=repeat, smooth=smooth,
                              scoring=scoring)
    return [(m.name, dict(m.stats)) for m in result.methods], list(result.warnings)


def run_monte_carlo(scenario_for_seed: Callable[[int], Scenario], seeds: Sequence[int], methods: Sequence[str], *,
                    tuning: Tuning | None = None, repeat: int = 1, scenario_info: Mapping[str, Any] | None = None,
                    progress: Progress | None = None, smooth: bool = False,
                    scoring: Scoring = "ok", workers: Workers = SEQUENTIAL) -> MonteCarloResult:
    """Simulate the scenario once per seed (``uwbcli.simulate.simulate_walk``), bench every method against
    the simulation's own truth, and collect every figure per run. ``workers``: where the runs go
    (:mod:`uwbcli.parallel`; the figures but the timings are the same wherever they run)."""
    names = bench_names(methods, smooth)
    values: dict[str, dict[str, list[float]]] = {m: {s.value: [] for s in Stat} for m in names}
    warnings: list[str] = []
    if progress:
        progress(0, len(seeds), "")

    def collect(k: int, run: tuple[list[tuple[str, dict[str, float]]], list[str]]) -> None:
        if progress:
            progress(k + 1, len(seeds), f"run {k + 1}/{len(seeds)} (seed {seeds[k]}) done")
        figures, notes = run
        for name, stats in figures:
            for key, v in stats.items():
                values[name].setdefault(key, []).append(v)
        warnings.extend(w for w in notes if w not in warnings)

    units = [(scenario_for_seed(seed), seed, list(methods), tuning, repeat, smooth, scoring) for seed in seeds]
    run_units(_run_seed, units, workers, collect)
    return MonteCarloResult(runs=len(seeds), seeds=list(seeds), methods=names, values=values,
                            scenario=dict(scenario_info or {}), repeat=repeat, warnings=warnings)
