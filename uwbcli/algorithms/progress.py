"""How a long solve says how far it got: a plain callback ``progress(done, total, stage)``, never rich.

A run's work is a tree of weighted parts (:class:`Work`): selfcal's start, its channel pass (Levenberg-Marquardt
rounds, noise draws), its track pass; a survey's anchor-anchor stage, its walk's start rounds and joint fit.
Each part owns a share of the bar, in proportion to its measured share of the time (docs/selfcal.md,
"Progress"), so that ``done / total`` grows about evenly in time and a bar's ETA is honest. An LM solve, whose
iteration count is not known in advance, counts its iterations against the number it usually takes and jumps
to its end when it converges. The callback sees integers: ``done`` never decreases, ``total`` is
:data:`TOTAL` throughout, and the last call (:meth:`Work.finish` of the top part) is ``(TOTAL, TOTAL)``.
Reporting never changes the work: a run with a callback gives the same numbers as one without.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

Progress = Callable[[int, int, str], None]  # (done, total, stage): the CLI's ProgressBar.update

TOTAL = 1000  # the units of every run's bar (a per mille of the work)


class _Sink:
    """The callback, called only when the count moves on (or the stage changes): never backwards."""

    def __init__(self, progress: Progress) -> None:
        self.progress = progress
        self.done = -1
        self.stage = ""

    def report(self, fraction: float, stage: str) -> None:
        done = max(self.done, min(TOTAL, int(fraction * TOTAL)))
        if done != self.done or stage != self.stage:
            self.done, self.stage = done, stage
            self.progress(done, TOTAL, stage)


class Work:
    """One part of a run's work: the share ``[lo, hi]`` of the whole (``Work(progress)`` is the whole).

    ``plan`` names its sub-parts and their weights; ``part(name)`` is the next one, taking its weight's share of
    what is left of this part, so a part done again (a refit nobody planned) shrinks the parts still to come
    instead of running past the end. ``at(fraction)`` reports how far into this part the work is.
    ``Work(None)`` reports nothing (every method is then a no-op on numbers only).
    """

    def __init__(self, progress: Progress | None = None, stage: str = "", *, _sink: _Sink | None = None,
                 _lo: float = 0.0, _hi: float = 1.0) -> None:
        self._sink = _sink if _sink is not None else (_Sink(progress) if progress is not None else None)
        self.stage = stage
        self._lo, self._hi = _lo, _hi
        self._cursor = _lo
        self._weights: dict[str, float] = {}
        self._pending: dict[str, None] = {}  # the parts not yet begun, in plan order
        self._pending_weight = 0.0  # their weights' sum (kept: a plan of thousands of parts, one per tag)

    def plan(self, *parts: tuple[str, float]) -> Work:
        """The parts this one is done in, with their weights (any positive scale); returns self."""
        self._weights = {name: max(float(w), 0.0) for name, w in parts}
        self._pending = dict.fromkeys(name for name, _ in parts)
        self._pending_weight = sum(self._weights[name] for name in self._pending)
        return self

    def part(self, name: str, stage: str | None = None) -> Work:
        """The next part, ``name`` of the plan: its weight over the weights of the parts not yet begun (itself
        included). ``stage``: what the bar says meanwhile (default: this part's stage and ``name``)."""
        weight = self._weights.get(name, 0.0)
        if name in self._pending:
            del self._pending[name]
            self._pending_weight = max(self._pending_weight - weight, 0.0) if self._pending else 0.0
        rest = weight + self._pending_weight
        lo = self._cursor
        hi = lo + (self._hi - lo) * (weight / rest if rest > 0 else 1.0)
        self._cursor = hi
        label = stage if stage is not None else (f"{self.stage}: {name}" if self.stage else name)
        child = Work(stage=label, _sink=self._sink, _lo=lo, _hi=hi)
        child.at(0.0)
        return child

    def split(self, weights: Sequence[float], stages: Sequence[str] | None = None) -> Iterator[Work]:
        """Consecutive parts in proportion to ``weights`` (e.g. one per tag, by epochs), each begun only when
        the one before is taken from the iterator; ``stages`` names them after this part's stage (default:
        they keep its name)."""
        self.plan(*((f"{k}", w) for k, w in enumerate(weights)))
        for k in range(len(weights)):
            label = self.stage if stages is None else f"{self.stage}: {stages[k]}" if self.stage else stages[k]
            yield self.part(f"{k}", stage=label)

    def at(self, fraction: float) -> None:
        """``fraction`` (0-1) of this part is done."""
        if self._sink is not None:
            f = min(max(float(fraction), 0.0), 1.0)
            self._sink.report(self._lo + (self._hi - self._lo) * f, self.stage)

    def finish(self) -> None:
        """This part is done (the whole run's: the callback's last call is ``(TOTAL, TOTAL)``)."""
        self._cursor = self._hi
        self.at(1.0)

    def iterations(self, expected: float) -> Callable[[int], None]:
        """A callback for an iterative solve: after ``k`` iterations, ``min(k / expected, 0.9)`` of this part
        (the solve's end, :meth:`finish`, takes it to 1 however few it needed)."""
        def step(k: int) -> None:
            self.at(min(k / max(expected, 1.0), 0.9))
        return step


def work_of(progress: Progress | Work | None) -> Work:
    """A top-level :class:`Work` for a callback (or the given one, or one that reports nothing)."""
    return progress if isinstance(progress, Work) else Work(progress)
