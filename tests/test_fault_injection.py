"""SIGKILL a real CLI run inside each checkpoint file's write, inside the CSV writes and between the checkpoint swap's
renames; SIGINT and SIGTERM inside an evaluation and inside checkpoint writes, a second SIGINT, a full disk: every
trial ends with the uninterrupted run's evaluation rows (benchmarks.fault_injection; the full sets, with kills from
outside, a read-only directory and a concurrent ``--resume`` too, are committed in benchmarks/results/)."""

from benchmarks.fault_injection import QUICK_POINTS, run_trials

#: The signal set's instants that ``make test`` runs (the full set: SIGNAL_POINTS).
QUICK_SIGNAL_POINTS = (
    "sigint:eval:2",
    "sigterm:fsync:model.zip:2:whole",
    "sigint2:fsync:replay_buffer.pkl:2:whole",
    "oserror:ENOSPC:replay_buffer.pkl:1",
)


def test_faults_at_any_instant_end_with_every_row_once(tmp_path):
    # One reference run for both sets.
    # (A kill from outside, time:F, and a concurrent --resume are in the committed full sets; the lock's refusal is
    # test_run_safety's too.)
    trials = run_trials([*QUICK_POINTS, *QUICK_SIGNAL_POINTS], str(tmp_path), jobs=2)
    for trial in trials:
        assert trial.interrupted, f"{trial.point}: the run ended before the instant"
        assert trial.ok, f"{trial.point}: {trial.problem}"
        assert trial.resumes == 1, trial
    # the instants cover every checkpoint file, both CSV files, the summary and the swap
    covered = {trial.point.split(":")[1] for trial in trials}
    checkpoint_files = {"model.zip", "model.zip.tmp", "replay_buffer.pkl", "chosen_goals.npy.tmp", "random_state.json.tmp"}
    assert {*checkpoint_files, "meta.json.tmp"} <= covered
    assert {"evaluations.csv.tmp", "progress.csv.tmp", "summary.json.tmp", "checkpoint.tmp"} <= covered


def test_the_committed_slow_run_killed_the_run_at_every_instant_and_lost_nothing():
    # benchmarks/results/fault_injection.csv: the 68-instant version (python -m benchmarks.fault_injection).
    from conftest import ROOT, read_rows

    from benchmarks.fault_injection import all_points

    rows = read_rows(f"{ROOT}/benchmarks/results/fault_injection.csv")
    assert [row["point"] for row in rows] == all_points()
    killed = [row for row in rows if row["interrupted"] == "True"]
    assert len(killed) >= 50 and all(row["ok"] == "True" and row["problem"] == "" for row in killed), rows
    # Only a kill from outside can miss: late in the run, under another load than the reference's, the run may
    # finish first. Every in-process instant was reached.
    assert all(row["point"].startswith("time:") for row in rows if row["interrupted"] != "True")


def test_the_committed_signal_run_stopped_the_run_at_every_instant_and_lost_nothing():
    from conftest import ROOT, read_rows

    from benchmarks.fault_injection import SIGNAL_POINTS

    rows = read_rows(f"{ROOT}/benchmarks/results/fault_injection_signals.csv")
    assert [row["point"] for row in rows] == list(SIGNAL_POINTS)
    stopped = [row for row in rows if row["interrupted"] == "True"]
    assert all(row["ok"] == "True" and row["problem"] == "" for row in stopped), rows
    assert all(":time:" in row["point"] for row in rows if row["interrupted"] != "True")
    assert len(stopped) >= len(rows) - 2
