"""Many inputs: glob expansion, the output naming rule, the point a file name names; the executor's error
travel (uwbcli.parallel) through a real local process pool."""

import re

import pytest

from uwbcli.errors import UwbError
from uwbcli.io.many import expand_inputs, output_folder, output_paths, point_from_filename
from uwbcli.parallel import Workers, run_units


def touch(path, text="t,tag,A0\n"):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_globs_are_expanded_sorted_and_explicit_paths_keep_their_order(tmp_path):
    for name in ("b.csv", "a.csv", "c.mcap", "sub/d.csv"):
        touch(tmp_path / name)
    got = expand_inputs([str(tmp_path / "c.mcap"), str(tmp_path / "*.csv")])
    assert got == [str(tmp_path / n) for n in ("c.mcap", "a.csv", "b.csv")]
    deep = expand_inputs([str(tmp_path / "**" / "*.csv")])
    assert deep == sorted(str(tmp_path / n) for n in ("a.csv", "b.csv", "sub/d.csv"))


def test_a_pattern_matching_nothing_a_file_named_twice_and_stdin_among_several_are_refused(tmp_path):
    a = touch(tmp_path / "a.csv")
    with pytest.raises(UwbError, match="no file matches") as err:
        expand_inputs([str(tmp_path / "*.mcap")])
    assert err.value.source == str(tmp_path / "*.mcap")
    with pytest.raises(UwbError, match="given twice"):
        expand_inputs([str(a), str(tmp_path / "*.csv")])
    with pytest.raises(UwbError, match="stdin"):
        expand_inputs(["-", str(a)])
    assert expand_inputs(["-"]) == ["-"]


def test_naming_rule_folder_and_refusals(tmp_path):
    a, b = touch(tmp_path / "x" / "walk.csv"), touch(tmp_path / "y" / "walk.mcap")
    assert output_folder("-", None, [str(a)]) is None
    assert output_folder("out/", None, [str(a)]) == "out/"
    with pytest.raises(UwbError, match="2 inputs need an output folder"):
        output_folder("-", None, [str(a), str(b)])
    with pytest.raises(UwbError, match="not both"):
        output_folder("t.csv", "out", [str(a)])
    out = tmp_path / "out"
    assert output_paths([str(a)], str(out), "mcap") == [str(out / "walk.mcap")] and out.is_dir()
    with pytest.raises(UwbError, match="would both be written to"):
        output_paths([str(a), str(b)], str(out), "csv")
    with pytest.raises(UwbError, match="is the input"):  # x/walk.csv into x/ as csv: itself
        output_paths([str(a)], str(tmp_path / "x"), "csv")


@pytest.mark.parametrize(("pattern", "name", "point"), [
    (r"(?P<point>P\d+)", "site2_P07_static.csv", "P07"),
    (r"site(\d)_(P\d+)", "site2_P07_static.csv", "2"),  # the first group
    (r"P\d+", "P11.mcap", "P11"),  # no group: the whole match
    (r"(P\d+)", "dir_P99/P03.csv", "P03"),  # the base name only
])
def test_point_from_filename(pattern, name, point):
    assert point_from_filename(re.compile(pattern), name) == point


def test_point_from_filename_errors_name_the_file():
    with pytest.raises(UwbError, match="does not match") as err:
        point_from_filename(re.compile(r"(P\d+)"), "logs/walk.csv")
    assert err.value.source == "logs/walk.csv"
    with pytest.raises(UwbError, match="point id"):
        point_from_filename(re.compile(r"^(.*)$"), "a b.csv")


def test_a_workers_expected_error_comes_back_located_and_results_keep_input_order(tmp_path):
    from uwbcli.io.summary import summarise_file

    good = [str(touch(tmp_path / f"{k}.csv", f"t,tag,A0\n{k}.0,T0,{k + 1}.5\n")) for k in range(3)]
    seen = []
    out = run_units(summarise_file, [(p,) for p in good], Workers(jobs=2), lambda i, s: seen.append(i))
    assert [s["source"] for s in out] == good and seen == [0, 1, 2]
    assert [s["epochs"] for s in out] == [1, 1, 1]
    missing = str(tmp_path / "missing.csv")
    with pytest.raises(UwbError) as err:
        run_units(summarise_file, [(good[0],), (missing,)], Workers(jobs=2))
    assert err.value.source == missing and err.value.message == "no such file"


def _unit(k: int) -> int:
    if k == 2:
        raise UwbError("bad unit")
    if k == 4:
        raise UwbError("bad line", source="four.csv", line=7)
    return 10 * k


def test_run_each_carries_on_past_bad_units_in_input_order():
    """The rule of commands on several logs: every unit runs, each failure reported (located, its input named
    when the error did not) in input order among the done ones; the results are the good units'."""
    from uwbcli.parallel import run_each

    events: list[str] = []
    done, failures = run_each(_unit, [(k,) for k in range(6)], [f"in{k}" for k in range(6)], Workers(),
                              lambda i, v: events.append(f"done {i}"), report=lambda e: events.append(str(e)))
    assert done == [(0, 0), (1, 10), (3, 30), (5, 50)]
    assert events == ["done 0", "done 1", "in2: bad unit", "done 3", "four.csv:7: bad line", "done 5"]
    assert failures.inputs == ["in2", "in4"] and failures.note(6) == "; 2 of 6 failed (in2, in4)"
    _, none = run_each(_unit, [(0,)], ["in0"])
    assert not none and none.note(1) == ""


@pytest.mark.parametrize("jobs", [1, 2])
def test_units_run_inside_the_contexts_the_command_set(jobs):
    """A process-wide setting of the parent (here decimal's precision) is put in effect in every worker."""
    import decimal

    units = [(decimal.Decimal(1), decimal.Decimal(3)), (decimal.Decimal(2), decimal.Decimal(3))]
    got = run_units(decimal.Decimal.__truediv__, units, Workers(jobs=jobs),
                    contexts=[(decimal.localcontext, decimal.Context(prec=4))])
    assert [str(v) for v in got] == ["0.3333", "0.6667"]
    plain = run_units(decimal.Decimal.__truediv__, units[:1], Workers(jobs=jobs))
    assert len(str(plain[0])) > 20  # the default precision (28 digits) without the context
