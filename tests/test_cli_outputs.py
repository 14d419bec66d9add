"""Every command refuses an output folder it cannot write and a damaged store in one paragraph
(exit code 2) before any trial runs; names resolve alike; large studies ask first; compile and
progress messages.

Unwritable folders are made two ways: a folder with its write permission removed (skipped when the
tests run as root, who writes through the permission bits: the reason is stated) and a path below a
regular file (no one, root included, can create a folder there).
"""

from __future__ import annotations

import argparse
import os
import re
import stat
import sys
import time
from pathlib import Path

import pytest

from shared_control import _numba_cache, checks
from shared_control.cli import main as cli_main
from shared_control.commands import compare
from shared_control.errors import DataFileError, InputError
from shared_control.study import runner
from shared_control.study.store import ResultsStore

ROOT = Path(__file__).resolve().parents[1]
SHORT = ROOT / "tests" / "data" / "study" / "short.toml"
ROOT_USER = hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.fixture(params=["read_only_folder", "below_a_file"])
def unwritable(request, tmp_path):
    """A folder path that cannot be written."""
    if request.param == "read_only_folder":
        if ROOT_USER:
            pytest.skip("running as root: chmod does not stop root from writing (the below_a_file case covers it)")
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(stat.S_IRUSR | stat.S_IXUSR)
        yield d / "out"
        d.chmod(stat.S_IRWXU)
    else:
        f = tmp_path / "a_file"
        f.write_text("x")
        yield f / "out"


def _fails(argv, capsys, *words):
    assert cli_main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("shared-control: error: ") and err.count("\n") == 1, err  # one paragraph
    for w in words:
        assert w in err, err
    return err


def _store(db: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).parent))
    from test_study_store import _row

    with ResultsStore(db) as st:
        for i in range(40):
            st.add(_row(i, metrics={"task_time_s": 1.0 + i, "note": "x" * 400}))
    return db


def test_check_writable_folder(tmp_path, unwritable):
    assert checks.check_writable_folder("--out", tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # nothing created
    before = sorted(tmp_path.rglob("*"))
    with pytest.raises(InputError, match=r"--out .*out: cannot (write there|be created).*nothing was run"):
        checks.check_writable_folder("--out", unwritable)
    f = tmp_path / "plain"
    f.write_text("")
    with pytest.raises(InputError, match="exists and is not a folder"):
        checks.check_writable_folder("--out", f)
    assert sorted(tmp_path.rglob("*")) == sorted([*before, f])  # the probes left nothing behind


@pytest.mark.parametrize("command", [
    ["run", "lab_6dof", "--record", "none", "--out", "{out}"],
    ["run", "lab_6dof", "--record", "{out}/trial.rrd", "--out", "{tmp}/runs"],
    ["run", "lab_6dof", "--record", "none", "--out", "{tmp}/runs", "--export-replay", "{out}/replay.csv"],
    ["compare", str(SHORT), "--operators", "stiff", "--out", "{out}"],
    ["demo", "--out", "{out}"],
    ["analyze", "analysis-pp-stiff", "--out", "{out}"],
])
def test_unwritable_output_stops_a_command_before_it_runs(command, unwritable, tmp_path, capsys, monkeypatch):
    def no_trial(*a, **k):
        raise AssertionError("a trial ran")

    monkeypatch.setattr("shared_control.trial.run_trial", no_trial)
    monkeypatch.setattr(runner, "run_local", no_trial)
    argv = [a.format(out=unwritable, tmp=tmp_path) for a in command]
    _fails(argv, capsys, str(unwritable), "nothing was run")
    assert not (tmp_path / "runs").exists()


def _commands_with_out_and_no_operands() -> list[str]:
    """The commands that take ``--out`` and no positional argument (the rest are tested above and below)."""
    from shared_control.cli import command_index

    found = []
    for words, entry in command_index().items():
        parser = argparse.ArgumentParser()
        entry.load().add_arguments(parser)
        flags = {s for a in parser._actions for s in a.option_strings}
        operands = [a for a in parser._actions if not a.option_strings and a.nargs not in ("?", "*")]
        if "--out" in flags and not operands:
            found.append(words)
    return found


@pytest.mark.parametrize("words", _commands_with_out_and_no_operands())
def test_every_bench_and_reproduction_refuses_an_unwritable_out_before_it_runs(words, unwritable, capsys):
    t = time.perf_counter()
    # a command whose --out is a file names its folder
    _fails([*words.split(), "--out", str(unwritable)], capsys, str(unwritable.parent), "nothing was run")
    assert time.perf_counter() - t < 5.0, "the check came after some of the command's work"


@pytest.mark.parametrize("command", [["export", "{db}"], ["report", "{db}"], ["export", "{db}", "--out", "{out}"],
                                     ["report", "{db}", "--out", "{out}", "--no-plots"]])
def test_unwritable_output_of_export_and_report(command, unwritable, tmp_path, capsys):
    db = _store(tmp_path / "study" / "results.sqlite")
    if "--out" not in command:  # the store's own folder is read-only: the store comes from elsewhere
        if unwritable.parent.is_file():
            pytest.skip("a store cannot live below a file; the read-only folder case covers the default --out")
        unwritable.mkdir()
        (unwritable / "results.sqlite").write_bytes(db.read_bytes())
        unwritable.chmod(stat.S_IRUSR | stat.S_IXUSR)
        db = unwritable / "results.sqlite"
    try:
        argv = [a.format(db=db, out=unwritable) for a in command]
        _fails(argv, capsys, str(unwritable))
    finally:
        if unwritable.is_dir():
            unwritable.chmod(stat.S_IRWXU)


def test_a_result_that_cannot_be_written_is_kept_elsewhere(unwritable):
    path, note = checks.write_text_or_keep(unwritable / "trial.json", '{"status": "success"}', "--out")
    assert path != unwritable / "trial.json" and path.read_text() == '{"status": "success"}'
    assert f"the result is kept in {path} instead" in note and str(unwritable / "trial.json") in note
    path.unlink()
    path.parent.rmdir()


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.9])
def test_a_truncated_store_is_named_with_what_to_do(tmp_path, capsys, fraction):
    db = _store(tmp_path / "results.sqlite")
    data = db.read_bytes()
    db.write_bytes(data[:int(len(data) * fraction)])
    with pytest.raises(DataFileError, match=r"results.sqlite: the results store is damaged .*Move it aside"):
        ResultsStore.open(db)
    assert db.read_bytes() == data[:int(len(data) * fraction)]  # left as it was
    for argv in (["export", str(db)], ["report", str(db)],
                 ["compare", str(SHORT), "--operators", "stiff", "--out", str(tmp_path)]):
        _fails(argv, capsys, f"{db}: the results store is damaged", ".recover", "run the study again")


def test_analyze_takes_names_and_refuses_a_trial_scenario(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert cli_main(["analyze", "analysis-pp-stiff", "--no-plot"]) == 0
    assert "analysis of " + str(ROOT / "scenarios" / "analysis-pp-stiff.toml") in capsys.readouterr().out
    for name in ("lab_6dof", "scenarios/lab_6dof.toml"):
        _fails(["analyze", name, "--no-plot"], capsys, "a trial scenario", "[scenario]", "analysis-pp-stiff",
               "not of `analyze`")


def _compare_args(argv):
    parser = argparse.ArgumentParser()
    compare.add_arguments(parser)
    return parser.parse_args(argv)


def test_operators_do_not_swallow_the_scenario():
    a = _compare_args(["--operators", "careful_expert", "lab_6dof"])
    assert a.scenario == "lab_6dof" and compare.operator_list(a.operators) == ["careful_expert"]
    a = _compare_args(["lab_6dof", "--operators", "careful_expert,stiff", "--operators", "relaxed"])
    assert compare.operator_list(a.operators) == ["careful_expert", "stiff", "relaxed"]
    assert compare.operator_list(None) is None
    with pytest.raises(InputError, match="--operators 'stiff,': an empty name"):
        compare.operator_list(["stiff,"])


def test_a_large_study_states_its_time_and_needs_yes(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("shared_control.study.design.build_design",
                        lambda *a, **k: (_ for _ in ()).throw(AssertionError("design built")))
    err = _fails(["compare", "lab_6dof", "--trials", "200", "--jobs", "2", "--out", str(tmp_path / "s")], capsys,
                 "a study of 3,000 trials (more than 2,000)", "add --yes to start it")
    per = runner.prior_trial_s(30.0)
    want = runner.estimate_s(3000, per, 2)
    assert f"{per:.1f} s of CPU a trial" in err
    assert f"about {compare._hms(want)} on {runner.parallel_workers(2)} worker(s)" in err
    assert not (tmp_path / "s").exists()


def test_the_header_shows_a_long_sweep_briefly():
    assert compare._values((1, 2, 3)) == "1, 2, 3"
    text = compare._values(tuple(range(1000)))
    assert text == "0, 1, 2, ..., 999 (1000 values)"


def _cold_cache_folder(tmp_path, monkeypatch, busy: float):
    """An empty configured cache folder, the load factor ``busy`` and progress lines every 0.1 s."""
    folder = tmp_path / "numba" / "0123456789abcdef"
    folder.mkdir(parents=True)
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(folder))
    monkeypatch.setenv("SHARED_CONTROL_NUMBA_DIGEST", "0123456789abcdef")
    monkeypatch.setattr(runner, "busy_factor", lambda workers: busy)
    monkeypatch.setattr(runner, "COMPILE_NOTE_EVERY_S", 0.1)
    return folder


def test_the_compile_is_announced_before_it_starts_and_measured(tmp_path, monkeypatch):
    """The first line says how long before the compile starts (entries missing x CPU per entry x load),
    progress lines count the entries written, and the compile's CPU time per entry is kept."""
    folder = _cold_cache_folder(tmp_path, monkeypatch, busy=2.0)
    events = []
    cpu = {"s": 100.0}  # the process's CPU clock: the compile takes 30 s of it
    monkeypatch.setattr(runner.time, "process_time", lambda: cpu["s"])

    def compile_(kinds):  # what numba does on a cold cache: writes an entry per compiled signature
        events.append(("compile", sorted(kinds)))
        for i in range(12):
            (folder / f"k{i}.nbc").write_bytes(b"")
            time.sleep(0.05)
        time.sleep(0.3)
        cpu["s"] += 30.0
        return 42.0

    monkeypatch.setattr(runner, "_warm", compile_)
    from shared_control.scenario import load_scenario

    sc = [load_scenario(SHORT).with_gains(g) for g in ("fixed", "precision", "fixed")]
    assert runner.prepare_kernels(sc, lambda m: events.append(("note", m))) == 42.0
    default_s = _numba_cache.ENTRIES_DEFAULT * _numba_cache.COMPILE_CPU_PER_ENTRY_S * 2.0
    assert events[0] == ("note", f"preparing compiled kernels, about {runner._about(default_s)} once (numba compiles "
                                 "the trial's loop for 6dof-none-fixed, 6dof-none-precision: about "
                                 f"{_numba_cache.ENTRIES_DEFAULT} kernel entries, load 2.0x the cores; later runs "
                                 "load them from the cache)")
    assert events[1] == ("compile", ["6dof-none-fixed", "6dof-none-precision"])
    ticks = [m for kind, m in events[2:] if kind == "note"]
    assert 2 <= len(ticks) <= 12, ticks
    assert all(re.fullmatch(rf"  preparing compiled kernels: \d+ of about {_numba_cache.ENTRIES_DEFAULT} entries, "
                            r"\d+ s so far, about \d+ (s|min) left", m) for m in ticks), ticks
    n_events = len(events)
    time.sleep(0.3)
    assert len(events) == n_events  # the ticking stopped with the compile
    cost = _numba_cache.compile_cost(["6dof-none-fixed"])
    assert cost == _numba_cache.CompileCost(2.5, 12, True)  # measured: 30 s / 12 entries, 12 entries when ready
    events.clear()
    runner.prepare_kernels(sc, lambda m: events.append(("note", m)))
    assert [e[0] for e in events] == ["compile"]  # warm: no announcement
    for marker in folder.glob(".warm-*"):  # a part-cold folder: half the entries gone, never marked ready
        marker.unlink()
    gone = sorted(folder.glob("*.nbc"))[:6]
    for f in gone:
        f.unlink()
    monkeypatch.setattr(runner, "_warm", lambda kinds: events.append(("load", sorted(kinds))) or 1.5)
    events.clear()
    runner.prepare_kernels(sc, lambda m: events.append(("note", m)))
    assert events[0] == ("note", "preparing compiled kernels, about 30 s (numba compiles the trial's loop for "
                                 "6dof-none-fixed, 6dof-none-precision: about 6 kernel entries of 12, load 2.0x the "
                                 "cores; later runs load them from the cache)")  # 6 x 2.5 s x 2
    assert _numba_cache.compile_cost(["6dof-none-fixed"]).cpu_per_entry_s == 2.5  # a load is not a compile
    assert _numba_cache.is_warm(["6dof-none-fixed", "6dof-none-precision"])
    for marker in folder.glob(".warm-*"):  # every entry there, never marked ready (an older run): hedged
        marker.unlink()
    for f in gone:
        f.write_bytes(b"")
    events.clear()
    runner.prepare_kernels(sc, lambda m: events.append(("note", m)))
    assert events[0] == ("note", "preparing compiled kernels (up to about 60 s if numba has not compiled them yet)")
    monkeypatch.delenv("SHARED_CONTROL_NUMBA_DIGEST")  # not configured: warmth unknown, said so
    events.clear()
    runner.prepare_kernels(sc, lambda m: events.append(("note", m)))
    assert events[0] == ("note", f"preparing compiled kernels (up to about {runner._about(default_s)} if numba has "
                                 "not compiled them yet)")
    assert _numba_cache.is_warm(["6dof-none-fixed"]) is None


def test_a_folder_other_commands_compiled_into_does_not_set_a_kinds_entry_count(tmp_path, monkeypatch):
    """A kind compiled into a folder that already held other kernels' entries (a bench's, another
    scenario's) is marked ready, but the folder's total is not kept as that kind's count: the next
    estimate for it still uses the default (or a count from an empty folder), never the inflated total."""
    folder = _cold_cache_folder(tmp_path, monkeypatch, busy=1.0)
    for i in range(300):  # what other commands left in the folder
        (folder / f"other{i}.nbc").write_bytes(b"")

    def compile_(kinds):
        for i in range(12):
            (folder / f"k{i}.nbc").write_bytes(b"")
        return 1.0

    monkeypatch.setattr(runner, "_warm", compile_)
    from shared_control.scenario import load_scenario

    runner.prepare_kernels([load_scenario(SHORT).with_gains("fixed")], lambda m: None)
    assert _numba_cache.is_warm(["6dof-none-fixed"])
    assert _numba_cache.compile_cost(["6dof-none-fixed"]).expected == _numba_cache.ENTRIES_DEFAULT


def test_a_compile_longer_than_estimated_says_so_instead_of_counting_down(tmp_path, monkeypatch):
    """Past the estimated entries (here 3 expected, 12 written) the progress line gives the count and
    says the time left is unknown: never "about 0 s left" while numba is still compiling."""
    folder = _cold_cache_folder(tmp_path, monkeypatch, busy=1.0)
    monkeypatch.setattr(_numba_cache, "ENTRIES_DEFAULT", 3)

    def compile_(kinds):
        for i in range(12):
            (folder / f"k{i}.nbc").write_bytes(b"")
            time.sleep(0.08)
        return 1.0

    monkeypatch.setattr(runner, "_warm", compile_)
    from shared_control.scenario import load_scenario

    notes: list[str] = []
    runner.prepare_kernels([load_scenario(SHORT).with_gains("fixed")], notes.append)
    ticks = notes[1:]
    over = [m for m in ticks if "more than" in m]
    assert over and all(re.fullmatch(r"  preparing compiled kernels: \d+ entries, more than the 3 estimated, "
                                     r"\d+ s so far; time left unknown", m) for m in over), ticks
    assert all(int(m.split()[3]) < 3 for m in ticks if m not in over), ticks


@pytest.mark.parametrize("command", [["export", "{db}"], ["report", "{db}", "--no-plots"]])
def test_a_store_in_a_read_only_folder_is_reported_by_export_and_report(command, tmp_path, capsys, monkeypatch):
    """The default --out is the store's folder; as root no folder can be made read-only, so the file
    system's answer is stood in for (the probe says what the kernel would: a read-only file system)."""
    db = _store(tmp_path / "study" / "results.sqlite")
    real = checks._probe
    monkeypatch.setattr(checks, "_probe", lambda folder: "Read-only file system" if folder == db.parent else real(folder))
    before = sorted(db.parent.iterdir())
    _fails([a.format(db=db) for a in command], capsys, f"--out {db.parent}: cannot write there: Read-only file system")
    assert sorted(db.parent.iterdir()) == before


def test_a_design_reports_its_progress_while_it_is_laid_out(monkeypatch):
    from shared_control.study import design

    monkeypatch.setattr(design, "PROGRESS_EVERY_S", 0.0)
    msgs: list[str] = []
    d = design.build_design(SHORT, gains=("fixed", "precision"), operators=["stiff"], trials=2,
                            sweeps=[design.parse_sweep("world.clearance_m=0.0005,0.0006")], progress=msgs.append)
    assert len(d.trials) == 8
    assert msgs[:2] == ["laying out the design: sweep grid points checked 1/2",
                        "laying out the design: sweep grid points checked 2/2"]
    assert msgs[-1] == "laying out the design: trials laid out 8/8"
    s = d.trials[5]  # each trial's scenario is made when asked for: its condition with its seed
    assert s.scenario.seed == s.seed and s.scenario.guidance.mode == s.gains == s.condition.guidance.mode


def test_the_first_estimate_is_stretched_by_the_machines_load(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (12.0, 12.0, 12.0))
    assert runner.busy_factor(2) == pytest.approx(7.0)   # 14 processes wanting 2 cores
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert runner.busy_factor(1) == 1.0                    # a quiet machine: the CPU time itself


def test_a_large_damaged_store_is_named_when_its_rows_are_read(tmp_path, monkeypatch):
    """Above the size checked page by page on opening, the damage shows when the rows are read."""
    from shared_control.study import store

    db = _store(tmp_path / "results.sqlite")
    data = db.read_bytes()
    db.write_bytes(data[:int(len(data) * 0.6)])
    monkeypatch.setattr(store, "QUICK_CHECK_MAX_BYTES", 0)
    with (pytest.raises(DataFileError, match=r"results.sqlite: the results store is damaged .*Move it aside"),
          ResultsStore.open(db) as st):
        st.rows()
