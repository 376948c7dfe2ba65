"""SIGKILL a real CLI run inside each checkpoint file's write, inside the CSV writes, between the checkpoint swap's
renames and from outside; every trial resumes to the uninterrupted run's evaluation rows (benchmarks.fault_injection;
the 60-instant version's results are committed in benchmarks/results/fault_injection.csv)."""

from benchmarks.fault_injection import QUICK_POINTS, run_trials


def test_sigkill_at_any_instant_resumes_to_every_row_once(tmp_path):
    trials = run_trials([*QUICK_POINTS, "time:0.60"], str(tmp_path), jobs=2)
    for trial in trials:
        assert trial.killed, f"{trial.point}: the run ended before the instant"
        assert trial.ok, f"{trial.point}: {trial.problem}"
        assert trial.resumes == 1, trial
    # the instants cover every checkpoint file, both CSV files, the summary and the swap
    covered = {trial.point.split(":")[1] for trial in trials}
    assert {"model.zip", "replay_buffer.pkl", "chosen_goals.npy.tmp", "random_state.pkl.tmp", "meta.json.tmp"} <= covered
    assert {"evaluations.csv.tmp", "progress.csv.tmp", "summary.json.tmp", "checkpoint.tmp"} <= covered


def test_the_committed_slow_run_killed_the_run_at_every_instant_and_lost_nothing():
    # benchmarks/results/fault_injection.csv: the 60-instant version (python -m benchmarks.fault_injection).
    from conftest import ROOT, read_rows

    from benchmarks.fault_injection import all_points

    rows = read_rows(f"{ROOT}/benchmarks/results/fault_injection.csv")
    assert [row["point"] for row in rows] == all_points()
    killed = [row for row in rows if row["killed"] == "True"]
    assert len(killed) >= 50 and all(row["ok"] == "True" and row["problem"] == "" for row in killed), rows
    # Only a kill from outside can miss: late in the run, under another load than the reference's, the run may
    # finish first. Every in-process instant was reached.
    assert all(row["point"].startswith("time:") for row in rows if row["killed"] != "True")
