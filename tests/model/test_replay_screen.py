"""The causal replay screen range preparation runs (model/replay.ReplayScreen): a run of rows repeating earlier
rows' whole range vectors is flagged from its RUN-th row on, whatever the chunks; a lone equal vector, a row equal
to the one before, rows of fewer than 3 ranges and repeats older than the window are not."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import examples
from uwbcli.model.replay import RUN, WINDOW_S, ReplayScreen, ReplaySpan


def _walk(n: int, seed: int, m: int = 4) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = 1000.0 + 0.1 * np.arange(n)
    return t, np.round(4.0 + np.linspace(0.0, 3.0, n)[:, None] + rng.normal(0.0, 0.1, (n, m)), 3)


def _flags(t: np.ndarray, r: np.ndarray, chunks: list[int] | None = None,
           tags: list[str] | None = None) -> tuple[np.ndarray, ReplayScreen]:
    screen = ReplayScreen()
    tags = tags or ["T0"] * len(t)
    flags = np.zeros(len(t), dtype=bool)
    bounds = np.cumsum([0] + (chunks or [len(t)]))
    for a, b in zip(bounds[:-1], bounds[1:]):
        out = screen.screen(tags[a:b], t[a:b], r[a:b])
        if out is not None:
            flags[a:b] = out
    return flags, screen


def test_a_replayed_block_is_flagged_from_its_run_th_row_and_its_span_named() -> None:
    t, r = _walk(600, 1)
    r[250:253] = r[249]  # the logger held a vector 4 rows (a row equal to the one before: no run of its own)
    r[300:400] = r[200:300]  # rows of 30-40 s carry the ranges of 20-30 s
    flags, screen = _flags(t, r)
    assert np.flatnonzero(flags).tolist() == list(range(300 + RUN - 1, 400))
    [span] = screen.spans
    assert (span.start_t, span.end_t, span.source_start_t, span.source_end_t) == (t[300], t[399], t[200], t[299])
    assert span.rows == 100 and span.flagged == screen.flagged == 101 - RUN
    assert "t 1030.000-1039.900 s (100 rows) repeat t 1020.000-1029.900 s" in screen.warning("log.csv")


def test_what_chance_or_a_stale_logger_gives_is_not_a_replay() -> None:
    t, r = _walk(600, 2)
    assert not _flags(t, r)[0].any() and ReplayScreen().warning() == ""
    r[350] = r[120]  # one lone equal vector: a static tag's chance
    r[401] = r[400]  # a row repeated (offset 1): the stale screen's concern
    r[402] = r[400]
    r[500:520, 1:] = np.nan  # two ranges a row: too few to judge
    r[520:540] = r[500:520]
    assert not _flags(t, r)[0].any()
    late = t.copy()
    late[300:] += WINDOW_S  # the same block repeated after the window: forgotten
    r2 = _walk(600, 3)[1]
    r2[300:400] = r2[200:300]
    assert not _flags(late, r2)[0].any() and _flags(t, r2)[0].sum() == 101 - RUN


@given(st.lists(st.integers(1, 97), min_size=1, max_size=12))
@examples(30)
def test_any_chunking_flags_the_same_rows_and_spans(sizes: list[int]) -> None:
    t, r = _walk(700, 4, m=5)
    tags = ["T0", "T1"] * 350
    r[110:116] = r[108:110].tolist() * 3  # a vector held over its tag's rows, then replayed with the rest
    r[400:460] = r[100:160]  # both tags: rows of one tag repeat that tag's rows (offset 150 of its own)
    r[600:604] = r[300:304]
    whole, ref = _flags(t, r, tags=tags)
    chunks = (sizes * (700 // sum(sizes) + 1))
    chunks = chunks[:int(np.searchsorted(np.cumsum(chunks), 700)) + 1]
    chunks[-1] -= sum(chunks) - 700
    parts, screen = _flags(t, r, chunks, tags)
    assert np.array_equal(whole, parts) and whole.sum() == 2 * (30 - RUN + 1) + 2 * (2 - RUN + 1)
    def key(s: ReplaySpan) -> tuple[str, float]:
        return s.tag, s.start_t

    assert sorted(screen.spans, key=key) == sorted(ref.spans, key=key) and screen.flagged == ref.flagged
