"""Issue 14's fuzz harness, the CLI's side: random values for every numeric option of every command, through the
installed ``uwb``. Each run ends in one usage error (exit 2) or, when the value is valid, in the command's first
I/O step on a missing input (exit 1): never a traceback, never a run. ``HYPOTHESIS_PROFILE=fuzz`` (with
``UWB_FUZZ_EXAMPLES``) runs the long version; docs/reliability.md has its figures."""

from __future__ import annotations

import click
from hypothesis import given
from hypothesis import strategies as st

from tests.cli.test_option_ranges import numeric_options
from tests.conftest import examples, run_uwb

OPTIONS = sorted(((name, param) for name, param in numeric_options()), key=lambda np: (np[0], np[1].opts[0]))
HOSTILE = ["nan", "NaN", "inf", "-inf", "1e308", "1e309", "-0", "1_0", "0x1f", " 1", "1e-400", "", "1" * 60, "١",
           "4294967296", "-9223372036854775809", "1e19", "0.1.2", "+", "e5"]
values = st.one_of(st.sampled_from(HOSTILE),
                   st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.integers(-10**30, 10**30).map(str),
                   st.floats(-1e4, 1e4).map(lambda v: f"{v:g}"),
                   st.text(max_size=12).filter(lambda s: "\x00" not in s))


def base_args(command: str, tmp: str) -> list[str]:
    """Arguments under which a valid option value makes ``command`` stop at its first input or output (exit 1)."""
    missing, blocked = f"{tmp}/missing.csv", f"{tmp}/afile/x"
    return {"localize": [missing, "--site", f"{tmp}/missing.json"],
            "convert": [missing, "-o", f"{blocked}.mcap"],
            "calibrate": [missing, "--site", f"{tmp}/missing.json", "-o", f"{blocked}.json"],
            "bench": [missing, "--site", f"{tmp}/missing.json"],
            "simulate": ["-d", blocked],
            "record": ["--input", missing, "-o", f"{blocked}.mcap"],
            "survey": [missing, "-o", f"{blocked}.json"],
            "plan": ["--site", f"{tmp}/missing.json"],
            "info": [missing]}.get(command, [missing])


@given(data=st.data())
@examples(30)
def test_fuzzed_numeric_options_end_in_one_error_never_a_traceback(tmp_path_factory, data):
    tmp = tmp_path_factory.mktemp("o")
    (tmp / "afile").write_text("a file, not a folder\n")
    command, param = data.draw(st.sampled_from(OPTIONS), label="option")
    value = data.draw(values, label="value")
    nargs = param.nargs if isinstance(param, click.Option) and param.nargs > 1 else 1
    r = run_uwb(command, *base_args(command, str(tmp)), param.opts[0], *[value] * nargs, timeout=60)
    err = r.stderr.decode(errors="replace")
    assert "Traceback" not in err and "Fatal Python error" not in err, (command, param.opts[0], value, err)
    assert r.returncode in (1, 2), (command, param.opts[0], value, r.returncode, err)
    if r.returncode == 1:
        assert err.count("\n") == 1 and err.startswith("uwb: error: "), (command, param.opts[0], value, err)
    else:
        assert "Error: " in err, (command, param.opts[0], value, err)
    assert not r.stdout
