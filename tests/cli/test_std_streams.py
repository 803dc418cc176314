"""stdout and the inputs (real processes): a report on stdout appended to one of the command's inputs
(`uwb info walk.csv >> walk.csv`) is refused as `-o walk.csv` is (before, info, doctor, bench and plan appended
their report to the log, truth or site file); a closed standard stream (`>&-`) is the null device (before, every
command was a traceback, `localize -o FILE` too), and data for a closed stdout is an error (it would be lost)."""

from __future__ import annotations

import shutil
import subprocess

from tests.conftest import SAMPLES, uwb_executable

SIM = SAMPLES / "sim"


def test_a_report_appended_to_an_input_is_refused(tmp_path):
    for name in ("walk.csv", "site.json", "truth.csv"):
        shutil.copy(SIM / name, tmp_path / name)
    runs = {"walk.csv": [["info", "walk.csv"], ["doctor", "walk.csv", "--site", SIM / "site.json"]],
            "truth.csv": [["bench", SIM / "walk.csv", "--site", SIM / "site.json", "--truth", "truth.csv",
                           "--algo", "ils"]],
            "site.json": [["plan", "--site", "site.json"]]}
    for target, commands in runs.items():
        for args in commands:
            with open(tmp_path / target, "ab") as out:
                proc = subprocess.run([uwb_executable(), *map(str, args)], stdout=out, stderr=subprocess.PIPE,
                                      cwd=tmp_path, timeout=120)
            assert proc.returncode == 1, (args, proc.stderr)
            assert proc.stderr.decode().strip() == (f"uwb: error: output <stdout> is the input {target} (the same "
                                                    "file): writing it would destroy the input; write elsewhere")
            assert (tmp_path / target).read_bytes() == (SIM / target).read_bytes()


def test_closed_standard_streams_are_the_null_device_and_data_for_a_closed_stdout_is_an_error(tmp_path):
    localize = ["localize", SIM / "walk.csv", "--site", SIM / "site.json", "--algo", "ils", "-o"]
    for k, (args, fd, code) in enumerate(((localize + ["{out}"], 1, 0),  # nothing for stdout: it may be closed
                                          (localize + ["{out}"], 2, 0),  # the logs have nowhere to go
                                          (localize + ["-"], 1, 1),  # the track would be lost: as `cat F >&-`
                                          (localize + ["-", "--format", "mcap"], 1, 1),
                                          (localize + ["/dev/stdout"], 1, 1),  # no way round it (was exit 0)
                                          (["info", SIM / "walk.csv"], 1, 1))):
        out = tmp_path / f"track{k}.csv"
        # a child whose descriptor 1 (or 2) is closed, as `>&-` leaves it
        child = f"import os, sys; os.close({fd}); os.execv(sys.argv[1], sys.argv[1:])"
        proc = subprocess.run(["python3", "-c", child, uwb_executable(), *(str(a).format(out=out) for a in args)],
                              capture_output=True, timeout=120)
        assert proc.returncode == code, (args, proc.stderr)
        assert b"Traceback" not in proc.stderr
        if code:
            assert proc.stderr.decode().splitlines()[-1] == (
                "uwb: error: standard output is closed (>&-): what this command writes there would be lost; give "
                "-o FILE, or leave stdout open")
        elif "{out}" in args:
            assert out.read_text().count("\n") == 601, args
