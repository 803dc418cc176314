"""What the status line and the summary line of a recording say."""

from __future__ import annotations

from collections import Counter

from uwbcli.record import RateMeter, RecordStats, Status


def test_status_line():
    s = Status(elapsed_s=12.4, connected=True, rates={"T0": 9.96}, epochs={"T0": 120, "T1": 3}, anchors=["A0", "A1"],
               dropped=1, bad_lines=2, reconnects=0, resets=1)
    assert s.line("/dev/ttyACM0") == ("/dev/ttyACM0 recording 12 s | T0 10.0/s (120) T1 0.0/s (3) | anchors A0 A1 | "
                                      "drops 1 | bad lines 2 | resets 1 | reconnects 0")
    lost = Status(0.0, False, {}, {}, [], 0, 0, 3, 0)
    assert lost.line("p") == ("p port lost, retrying 0 s | no epochs yet | anchors - | drops 0 | bad lines 0 | "
                              "resets 0 | reconnects 3")


def test_rate_meter_counts_the_window():
    meter = RateMeter(window_s=5.0)
    for _ in range(10):
        meter.tick("T0")
    assert meter.rates(elapsed_s=2.0)["T0"] == 5.0  # 10 epochs over the 2 s since the start
    assert meter.rates(elapsed_s=100.0)["T0"] == 2.0  # 10 epochs in the 5 s window


def test_kept_epochs_and_summary():
    st = RecordStats("x.txt", "trek1000", False, counters=Counter(dropped=1, seq_gaps=1))
    st.kept("T0", {"A0": 1.0, "A1": 2.0}, 5.0)
    st.kept("T0", {"A2": 1.0}, 5.1)
    assert st.total_epochs == 2 and list(st.anchors) == ["A0", "A1", "A2"] and (st.first_t, st.last_t) == (5.0, 5.1)
    assert st.summary().startswith("2 epochs (T0 2); anchors A0 A1 A2; 1 dropped in 1 seq gaps; 0 bad lines")
