"""The ahead-of-time kernel module (uwbcli/algorithms/aot.py, bound by jit.load_kernels).

One module is built per sources (the session fixture: ``python -m uwbcli.algorithms.aot``, what a user runs;
about a minute of CPU when it is not in the kernels cache yet, nothing when it is). With it, the filters give
the JIT's tracks bit for bit (and the plain path's to 1e-9) without numba in the process; a module built from
other sources is not loaded; a corrupt or half-written file, or a cache dir that cannot be written, costs one
line on stderr and the run still succeeds with the same track.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import uwb_executable
from uwbcli.algorithms import exports, jit

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples" / "sim"  # 600 epochs
pytestmark = pytest.mark.skipif(not jit.ENABLED, reason="numba is not installed (or UWB_NO_JIT is set)")
CLEAN = {k: v for k, v in os.environ.items() if k not in ("UWB_NO_JIT", "UWB_NO_AOT", "UWB_AOT_MIN_EPOCHS",
                                                          "UWB_JIT_MIN_EPOCHS")}


@pytest.fixture(scope="session")
def aot_module() -> Path:
    """The module for the current sources, in the kernels cache (built once if it is not there)."""
    done = subprocess.run([sys.executable, "-m", "uwbcli.algorithms.aot"], env=CLEAN, cwd=ROOT, capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    path = Path(done.stdout.strip())
    assert path.is_file() and path == exports.kernels_path()
    return path


def _tracks_in_a_process(tmp_path: Path, label: str, **env: str) -> tuple[dict[str, np.ndarray], list[str]]:
    """tests/algorithms/test_jit.py's tracks() in a fresh process with ``env``; also what it says of itself:
    jit.mode(), whether numba was imported, how many kernel calls did not fit the module's signatures."""
    out = tmp_path / f"{label}.npz"
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import jit\n"
            "from tests.algorithms.test_jit import tracks\n"
            "if sys.argv[3] == 'jit': jit.compile_kernels()\n"
            "out = tracks(); np.savez(sys.argv[2], **out)\n"
            "print(jit.mode(), 'numba' in sys.modules, jit._state.get('misfits', 0))")
    done = subprocess.run([sys.executable, "-c", code, str(ROOT), str(out), label], env={**CLEAN, **env}, cwd=ROOT,
                          capture_output=True, text=True, check=True)
    with np.load(out) as f:
        return {k: f[k] for k in f.files}, done.stdout.split()


def test_the_module_gives_the_jits_tracks_without_numba(aot_module, tmp_path):
    aot, said = _tracks_in_a_process(tmp_path, "aot", UWB_KERNELS_DIR=str(aot_module.parent), UWB_AOT_MIN_EPOCHS="0",
                                     UWB_JIT_MIN_EPOCHS="1000000000")
    assert said == ["aot", "False", "0"]  # bound, numba never imported, every call of the hot path native
    plain, said = _tracks_in_a_process(tmp_path, "plain", UWB_NO_JIT="1")
    assert said[0] == "plain"
    compiled, said = _tracks_in_a_process(tmp_path, "jit", UWB_NO_AOT="1")
    assert said[:2] == ["jit", "True"]
    assert set(aot) == set(plain) == set(compiled)
    for key in sorted(aot):
        np.testing.assert_array_equal(aot[key], compiled[key], err_msg=key)  # bit for bit (NaN where NaN)
        np.testing.assert_allclose(aot[key], plain[key], rtol=0, atol=1e-9, equal_nan=True, err_msg=key)


def test_a_short_run_binds_the_module_from_the_aot_threshold(aot_module):
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import REGISTRY, jit\n"
            "from tests.algorithms.test_jit import hard_log\n"
            "anchors, t, r = hard_log(); n = int(sys.argv[2])\n"
            "REGISTRY['ckf-c'](anchors).run(t[:n], r[:n]); print(jit.mode(), 'numba' in sys.modules)")
    env = {**CLEAN, "UWB_KERNELS_DIR": str(aot_module.parent)}
    for n, said in ((jit.DEFAULT_AOT_MIN_EPOCHS - 1, "plain False"), (jit.DEFAULT_AOT_MIN_EPOCHS, "aot False")):
        done = subprocess.run([sys.executable, "-c", code, str(ROOT), str(n)], env=env, cwd=ROOT, check=True,
                              capture_output=True, text=True)
        assert done.stdout.strip() == said, n


def test_the_tuples_that_fitted_are_remembered_and_one_that_does_not_is_never_taken(aot_module):
    # step() calls ekf_track once an epoch with the filter's own Model, Limits, Scratch: checked once, remembered;
    # a Scratch that does not fit (a float32 array) runs the plain function each time (its calls of other exported
    # kernels with that array do not fit either), whatever fitted before
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import REGISTRY, jit\n"
            "from tests.algorithms.test_jit import hard_log\n"
            "anchors, t, r = hard_log(); f = REGISTRY['ekf-c'](anchors); f.run(t[:100], r[:100])\n"
            "good = f._scratch; bad = good._replace(x=good.x.astype(np.float32)); said = [jit.mode()]\n"
            "for k, s in enumerate([good, good, bad, good, bad, good]):\n"
            "    f._scratch = s; f.step(t[100 + k], r[100 + k]); said.append(jit._state.get('misfits', 0))\n"
            "print(*said)")
    env = {**CLEAN, "UWB_KERNELS_DIR": str(aot_module.parent), "UWB_AOT_MIN_EPOCHS": "0"}
    done = subprocess.run([sys.executable, "-c", code, str(ROOT)], env=env, cwd=ROOT, check=True, capture_output=True,
                          text=True)
    mode, *misfits = done.stdout.split()
    steps = [int(b) - int(a) for a, b in zip(["0"] + misfits, misfits)]  # each step's calls that did not fit
    assert mode == "aot" and steps[:2] == steps[3::2] == [0, 0] and steps[2] == steps[4] > 0, misfits


def test_selfcal_with_the_modules_banded_cholesky_gives_the_plain_numbers_bit_for_bit(aot_module, tmp_path):
    # the compiled factor (algorithms/banded.py) fuses each update as OpenBLAS's axpy does: LAPACK's pbtrf exactly
    code = ("import sys, numpy as np; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import Tuning, jit\n"
            "from uwbcli.algorithms.selfcal import self_calibrate\n"
            "from uwbcli.io.rangelog import read_range_log\nfrom uwbcli.io.site import read_site\n"
            "from uwbcli.model import RangeTable\n"
            "site = read_site(sys.argv[3])\n"
            "table = RangeTable.from_epochs(read_range_log(sys.argv[2]), site.anchor_ids)\n"
            "res = self_calibrate(table.t, table.ranges, site.anchor_xy(), Tuning(), loss='huber')\n"
            "np.savez(sys.argv[4], x=res.x, y=res.y, sx=res.sx, b=res.bias_m, s=res.scale_factor_error,\n"
            "         n=res.noise_m, c=res.channel_covariance); print(jit.mode(), 'numba' in sys.modules)")
    said, out = [], []
    for label, env in (("aot", {"UWB_KERNELS_DIR": str(aot_module.parent)}), ("plain", {"UWB_NO_JIT": "1"})):
        out.append(tmp_path / f"{label}.npz")
        done = subprocess.run([sys.executable, "-c", code, str(ROOT), str(SAMPLES / "walk.csv"),
                               str(SAMPLES / "site.json"), str(out[-1])], env={**CLEAN, **env}, cwd=ROOT, check=True,
                              capture_output=True, text=True)
        said.append(done.stdout.strip())
    assert said == ["aot False", "plain False"]
    with np.load(out[0]) as aot, np.load(out[1]) as plain:
        for key in plain.files:
            np.testing.assert_array_equal(aot[key], plain[key], err_msg=key)


def _localize(tmp_path: Path, label: str, cwd: Path | None = None, **env: str
              ) -> tuple[subprocess.CompletedProcess[str], Path]:
    """`uwb localize` (ekf-c) of the 600-epoch sample with ``env``: the process and its track."""
    out = tmp_path / f"{label}.csv"
    run = subprocess.run([uwb_executable(), "localize", str(SAMPLES / "walk.csv"), "--site", str(SAMPLES / "site.json"),
                          "--algo", "ekf-c", "-o", str(out)], env={**CLEAN, **env}, capture_output=True, text=True,
                         timeout=300, cwd=cwd)
    return run, out


def test_a_module_of_other_sources_is_not_loaded(aot_module, tmp_path):
    """The module's name is a hash of every source of the package: an edit gives another name, and a file of
    another name in the cache is never imported."""
    copy = tmp_path / "src"
    shutil.copytree(ROOT / "uwbcli", copy / "uwbcli", ignore=shutil.ignore_patterns("__pycache__"))
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from uwbcli.algorithms import exports; "
            "print(exports.kernels_name())")

    def name() -> str:
        return subprocess.run([sys.executable, "-c", code, str(copy)], env=CLEAN, capture_output=True, text=True,
                              check=True).stdout.strip()
    assert name() == exports.kernels_name()  # the same sources elsewhere: the same module
    with open(copy / "uwbcli" / "algorithms" / "linalg.py", "a") as f:
        f.write("# an edit\n")
    assert name() != exports.kernels_name()
    stale = tmp_path / "kernels"
    stale.mkdir()
    shutil.copy(aot_module, stale / aot_module.name.replace(exports.kernels_name(), "uwb_kernels_" + "0" * 20))
    run, _ = _localize(tmp_path, "stale", UWB_KERNELS_DIR=str(stale), UWB_AOT_MIN_EPOCHS="0",
                       UWB_JIT_MIN_EPOCHS="1000000000")
    assert run.returncode == 0 and "warning" not in run.stderr


@pytest.mark.parametrize("damage", ["garbage", "half"])
def test_a_damaged_module_costs_one_line_and_the_run_succeeds(aot_module, tmp_path, damage):
    plain_run, plain = _localize(tmp_path, "plain", UWB_NO_JIT="1")
    assert plain_run.returncode == 0
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    data = aot_module.read_bytes()
    (kernels / aot_module.name).write_bytes(b"not an ELF file\n" * 64 if damage == "garbage" else data[:len(data) // 2])
    run, out = _localize(tmp_path, damage, UWB_KERNELS_DIR=str(kernels), UWB_AOT_MIN_EPOCHS="0",
                         UWB_JIT_MIN_EPOCHS="1000000000")
    assert run.returncode == 0, run.stderr
    warnings = [line for line in run.stderr.splitlines() if "compiled kernels" in line]
    assert len(warnings) == 1 and warnings[0].startswith("uwb: warning: cannot load the compiled kernels")
    assert "Traceback" not in run.stderr
    assert out.read_bytes() == plain.read_bytes()


def test_a_failed_build_falls_back_to_the_jit_in_one_line(tmp_path):
    plain_run, plain = _localize(tmp_path, "plain", UWB_NO_JIT="1")
    not_a_dir = tmp_path / "file"
    not_a_dir.write_text("a file where the kernels cache dir should be\n")
    run, out = _localize(tmp_path, "jit", UWB_KERNELS_DIR=str(not_a_dir), UWB_JIT_MIN_EPOCHS="0")
    assert run.returncode == 0, run.stderr
    warnings = [line for line in run.stderr.splitlines() if "compiled kernels" in line]
    assert len(warnings) == 1 and warnings[0].startswith("uwb: warning: cannot build the compiled kernels")
    assert "Traceback" not in run.stderr
    np.testing.assert_allclose(np.genfromtxt(out, delimiter=",", skip_header=1, usecols=(1, 2, 3)),
                               np.genfromtxt(plain, delimiter=",", skip_header=1, usecols=(1, 2, 3)), atol=1e-9)


def test_fits_takes_what_the_native_code_takes_only():
    a = np.zeros((3, 4))
    assert exports.fits(a, "f2") and exports.fits(a, "F2")
    assert not exports.fits(a.T, "f2")  # Fortran order: another layout
    assert not exports.fits(a[:, ::2], "f2")
    assert not exports.fits(a, "f1") and not exports.fits(a.astype(np.float32), "f2")
    assert not exports.fits(a.astype(">f8"), "f2")  # byte-swapped
    ro = a.copy()
    ro.flags.writeable = False
    assert exports.fits(ro, "f2") and not exports.fits(ro, "F2")  # read-only: an input, never an output
    assert exports.fits(1.0, "f") and exports.fits(np.float64(1.0), "f") and not exports.fits(1, "f")
    assert exports.fits(3, "i") and not exports.fits(True, "i") and not exports.fits(3.0, "i")
    assert exports.fits((1.0, a), ("f", "f2")) and not exports.fits((1.0,), ("f", "f2"))


def test_without_a_c_compiler_the_first_long_run_says_so_once_and_later_ones_use_the_jit(tmp_path):
    """numba's AOT needs a C compiler (CC names it): the first run that would build says so in one line and
    notes the failure beside the module; a later run goes to the JIT at once, silently."""
    _, plain = _localize(tmp_path, "plain", UWB_NO_JIT="1")
    kernels = tmp_path / "kernels"
    for k in range(2):
        run, out = _localize(tmp_path, f"run{k}", UWB_KERNELS_DIR=str(kernels), UWB_JIT_MIN_EPOCHS="0",
                             CC=str(tmp_path / "no-such-compiler"))
        assert run.returncode == 0, run.stderr
        warnings = [line for line in run.stderr.splitlines() if "compiled kernels" in line]
        assert len(warnings) == (1 if k == 0 else 0), run.stderr
        assert "Traceback" not in run.stderr
        np.testing.assert_allclose(np.genfromtxt(out, delimiter=",", skip_header=1, usecols=(1, 2, 3)),
                                   np.genfromtxt(plain, delimiter=",", skip_header=1, usecols=(1, 2, 3)), atol=1e-9)
    # no module, no temporary left (the builds' lock file stays, as a lock file does)
    assert [p.suffix for p in kernels.iterdir() if p.name != ".build.lock"] == [".failed"]



def test_a_damaged_module_is_built_again_by_this_package_from_any_directory(tmp_path):
    """A module that will not load is said once and built again in its place (here that build fails: no C
    compiler, one more line and the note); the build is this package's even when the run starts in a directory
    holding another ``uwbcli`` (``python -m`` puts the working directory first on sys.path)."""
    _, plain = _localize(tmp_path, "plain", UWB_NO_JIT="1")
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    (kernels / exports.kernels_path().name).write_bytes(b"not an ELF file\n" * 64)
    other = tmp_path / "elsewhere" / "uwbcli" / "algorithms"
    other.mkdir(parents=True)
    for package in (other.parent, other):
        (package / "__init__.py").write_text("")
    (other / "aot.py").write_text("import sys\nprint('ANOTHER CHECKOUT', file=sys.stderr)\nsys.exit(3)\n")
    run, out = _localize(tmp_path, "again", cwd=other.parent.parent, UWB_KERNELS_DIR=str(kernels),
                         UWB_AOT_MIN_EPOCHS="0", UWB_JIT_MIN_EPOCHS="0", CC=str(tmp_path / "no-such-compiler"))
    assert run.returncode == 0, run.stderr
    warnings = [line for line in run.stderr.splitlines() if "compiled kernels" in line]
    assert len(warnings) == 2, run.stderr
    assert warnings[0].startswith("uwb: warning: cannot load the compiled kernels")
    assert warnings[1].startswith("uwb: warning: cannot build the compiled kernels") and "ANOTHER" not in run.stderr
    assert "Traceback" not in run.stderr
    assert (kernels / (exports.kernels_name() + ".failed")).is_file()
    np.testing.assert_allclose(np.genfromtxt(out, delimiter=",", skip_header=1, usecols=(1, 2, 3)),
                               np.genfromtxt(plain, delimiter=",", skip_header=1, usecols=(1, 2, 3)), atol=1e-9)


def test_builds_wait_for_each_other(aot_module, tmp_path):
    """Two builders at once (--jobs N, Dask workers on a fresh cache): the second waits on the kernels dir's lock
    and finds the first one's module instead of building its own."""
    import fcntl

    lock = open(aot_module.parent / ".build.lock", "a")
    fcntl.flock(lock.fileno(), fcntl.LOCK_EX)  # a build in progress
    waiter = subprocess.Popen([sys.executable, "-m", "uwbcli.algorithms.aot"], env=CLEAN, cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            waiter.wait(timeout=3)  # blocked on the lock
    finally:
        lock.close()  # the build ends
    out, err = waiter.communicate(timeout=60)
    assert waiter.returncode == 0, err
    assert Path(out.strip()) == aot_module


def test_a_build_removes_only_the_modules_no_run_has_loaded_for_a_month(tmp_path):
    """exports.remove_stale, as aot.main calls it after a build: the modules (and failed-build notes) of other
    sources older than STALE_DAYS go, a recent one, the one just built, its note and foreign files stay; a
    killed build's directory goes a day on; loading a module (note_loaded) makes an old one recent."""
    import time

    suffix = ".cpython-311-x86_64-linux-gnu.so"
    keep = tmp_path / ("uwb_kernels_" + "a" * 20 + suffix)
    month = time.time() - (exports.STALE_DAYS + 1) * 86400
    names = {"keep": keep.name, "keep-note": "uwb_kernels_" + "a" * 20 + ".failed",
             "old": "uwb_kernels_" + "b" * 20 + suffix, "old-note": "uwb_kernels_" + "b" * 20 + ".failed",
             "recent": "uwb_kernels_" + "c" * 20 + suffix, "used": "uwb_kernels_" + "d" * 20 + suffix,
             "foreign": "uwb_kernels_notes.txt", "lock": ".build.lock"}
    for label, name in names.items():
        (tmp_path / name).write_bytes(b"x")
        if label != "recent":
            os.utime(tmp_path / name, (month, month))
    killed = tmp_path / ".build-x1y2"
    killed.mkdir()
    (killed / "half.so").write_bytes(b"x")
    os.utime(killed, (month, month))
    exports.note_loaded(tmp_path / names["used"])
    removed = exports.remove_stale(keep)
    assert sorted(p.name for p in removed) == sorted([names["old"], names["old-note"], killed.name])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(set(names.values()) - {names["old"], names["old-note"]})


def test_a_run_that_loads_the_module_marks_it_used(aot_module, tmp_path):
    kernels = tmp_path / "kernels"
    kernels.mkdir()
    shutil.copy(aot_module, kernels / aot_module.name)
    month = os.stat(aot_module).st_mtime - (exports.STALE_DAYS + 1) * 86400
    os.utime(kernels / aot_module.name, (month, month))
    run, _ = _localize(tmp_path, "used", UWB_KERNELS_DIR=str(kernels))
    assert run.returncode == 0 and "warning" not in run.stderr, run.stderr
    assert os.stat(kernels / aot_module.name).st_mtime > month + 86400
