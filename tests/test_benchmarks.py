"""The benchmark grids, their runner, the cost benchmark and the report."""

import csv
import functools
import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT, TINY_CLI, TINY_NETS, read_rows, stopping_child, tiny_ddpg_her, wait_for_line

from benchmarks import report, run_grid
from benchmarks.grids import GRIDS, Run
from sb3_vds.tools import run_dir


def test_grid_methods_are_spelled_as_combinations():
    methods = {run.method for runs in GRIDS.values() for run in runs}
    assert {
        "ddpg+her",
        "ddpg+her+vds",
        "sac+her+vds",
        "ddpg+vds",
        "ddpg",
        "ddpg+her+vds[disagreement=tanh]",
        "ddpg+her+vds[ensemble-size=5]",
    } <= methods
    main = GRIDS["main-mazes"]
    assert len(main) == 30 and {run.timesteps for run in main} == {100_000}
    run = Run("MazeB-v0", curriculum="vds", seed=2, ensemble=(("ensemble_size", 5),))
    args = run.train_args("logs")
    assert args[args.index("--ensemble-size") + 1] == "5" and "--resume" in args


def test_runner_match_selects_a_subset(capsys):
    assert run_grid.main(["--grid", "main-mazes", "--match", "MazeB-v0/*vds/s[01]", "--list"]) == 0
    keys = [line.split()[1] for line in capsys.readouterr().out.splitlines() if line.startswith(("done", "todo"))]
    assert keys == ["MazeB-v0/ddpg+her+vds/s0", "MazeB-v0/ddpg+her+vds/s1"]
    with pytest.raises(SystemExit):
        run_grid.main(["--grid", "main-mazes", "--match", "MazeZ-v0/*", "--list"])
    assert "see --list for the keys" in capsys.readouterr().err
    # A variant's brackets are a glob class: the error says how to write them literally, and that works.
    with pytest.raises(SystemExit):
        run_grid.main(["--grid", "baseline-mazeb", "--match", "MazeB-v0/ddpg+her[sb3]/*", "--list"])
    assert "write '[[]' for a literal '['" in capsys.readouterr().err
    assert run_grid.main(["--grid", "baseline-mazeb", "--match", "MazeB-v0/ddpg+her[[]sb3]/s4", "--list"]) == 0
    assert capsys.readouterr().out.split()[1:2] == ["MazeB-v0/ddpg+her[sb3]/s4"]


def _tiny_runs():
    return [
        Run(
            "MazeA-v0",
            curriculum=curriculum,
            seed=0,
            timesteps=200,
            eval_freq=100,
            eval_episodes=2,
            extra_args=tuple(TINY_CLI + (TINY_NETS if curriculum == "vds" else [])),
        )
        for curriculum in ("uniform", "vds")
    ]


def test_runner_runs_resumes_and_collects(tmp_path):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")

    def execute(run):
        return run_grid.execute(run, runs_dir, results_dir)

    statuses = run_grid.run_local(_tiny_runs(), jobs=2, executor=execute)
    assert all(status.startswith("finished") for status in statuses), statuses
    assert all(run_grid.is_finished(run, results_dir) for run in _tiny_runs())
    # Finished work is never redone.
    assert run_grid.run_local(_tiny_runs(), jobs=1, executor=execute)[0].startswith("done already")
    path = run_grid.collect("tiny", _tiny_runs(), results_dir)
    rows = read_rows(path)
    assert set(rows[0]) == set(run_grid.RESULT_FIELDS)
    assert {row["method"] for row in rows} == {"ddpg+her", "ddpg+her+vds"}
    assert [int(row["timesteps"]) for row in rows] == [100, 200, 100, 200]
    with open(os.path.join(run_grid.result_dir(_tiny_runs()[1], results_dir), "summary.json")) as file:
        command = json.load(file)["command"]
    assert command.startswith("python -m sb3_vds.train --env MazeA-v0") and "--curriculum vds" in command
    # An interrupted run (budget raised) resumes from its checkpoint rather than starting over.
    longer = Run(
        "MazeA-v0",
        curriculum="vds",
        seed=0,
        timesteps=300,
        eval_freq=100,
        eval_episodes=2,
        extra_args=_tiny_runs()[1].extra_args,
    )
    before = read_rows(os.path.join(run_grid.result_dir(longer, results_dir), "evaluations.csv"))
    assert execute(longer).startswith("finished")
    after = read_rows(os.path.join(run_grid.result_dir(longer, results_dir), "evaluations.csv"))
    assert [int(row["timesteps"]) for row in after] == [100, 200, 300]
    assert after[:2] == before  # the first 200 steps were not redone (same rows, same wall-clock)
    # The 200-step grid still reads its own budget's part of the shared run, and the command that made it.
    with open(os.path.join(run_grid.result_dir(longer, results_dir), "summary.json")) as file:
        summary = json.load(file)
    assert summary["earlier_commands"] == [{"timesteps": 200, "command": command}]
    assert [int(row["timesteps"]) for row in read_rows(run_grid.collect("tiny", _tiny_runs(), results_dir))] == [100, 200] * 2
    steps, _, short = report.load(_tiny_runs()[1], results_dir)
    assert list(steps) == [100, 200] and short["timesteps"] == 200 and short["command"] == command
    assert short["wall_seconds"] == float(before[1]["wall_seconds"]) < summary["wall_seconds"]
    # Without its checkpoint (a new checkout), continuing it further would start from step 0 and replace the
    # published run: refused, the published files untouched.
    shutil.rmtree(os.path.join(runs_dir, longer.key))
    further = replace(longer, timesteps=400)
    status = execute(further)
    assert status.startswith(f"not started {longer.key}: it is published at 300 steps") and "no checkpoint" in status
    assert read_rows(os.path.join(run_grid.result_dir(longer, results_dir), "evaluations.csv")) == after


def test_runner_trains_with_the_checkout_it_is_given(tmp_path, capsys):
    # A grid keeps the code it started with: the training process is that checkout's sb3_vds.train.
    checkout = tmp_path / "pinned"
    (checkout / "sb3_vds").mkdir(parents=True)
    (checkout / "sb3_vds" / "__init__.py").write_text("")
    (checkout / "sb3_vds" / "train.py").write_text(
        "import os, sys\nopen(os.path.join(os.path.dirname(__file__), 'ran'), 'w').write(' '.join(sys.argv[1:]))\n"
        "sys.exit(3)\n"
    )
    run = _tiny_runs()[0]
    status = run_grid.execute(run, str(tmp_path / "runs"), str(tmp_path / "results"), checkout=str(checkout))
    assert (checkout / "sb3_vds" / "ran").read_text().startswith(f"--env {run.env}")
    assert status.startswith("FAILED (3)") and not run_grid.is_finished(run, str(tmp_path / "results"))
    # A directory without sb3_vds.train is refused before anything runs (--list would only print).
    with pytest.raises(SystemExit):
        run_grid.main(["--grid", "main-mazes", "--train-checkout", str(tmp_path), "--list"])
    assert "no sb3_vds/train.py there; give an sb3_vds checkout" in capsys.readouterr().err


def test_runner_on_a_local_ray_instance(tmp_path, monkeypatch):
    importlib.import_module("ray")  # pinned by the tests extra: never skipped
    # Ray runs its workers at nice 15, where beside the suite's other tests (and any other work on the machine) the
    # task's training would wait for minutes; the raylet it starts reads the niceness from its environment.
    monkeypatch.setenv("RAY_worker_niceness", "0")
    runs_dir, worker_results = str(tmp_path / "runs"), str(tmp_path / "worker_results")
    results_dir = str(tmp_path / "results")
    run = _tiny_runs()[1]
    statuses = run_grid.run_ray(
        [run],
        "local",
        jobs=1,
        executor=lambda r: run_grid.execute(r, runs_dir, worker_results),
        results_dir=results_dir,
        worker_results_dir=worker_results,
    )
    assert statuses[0].startswith("finished")
    # The task's result files came back to the driver's results (as they must from a node without shared disk).
    assert run_grid.is_finished(run, results_dir)
    for name in run_grid.RESULT_FILES:
        with open(os.path.join(run_grid.result_dir(run, results_dir), name)) as mine:
            with open(os.path.join(run_grid.result_dir(run, worker_results), name)) as theirs:
                assert mine.read() == theirs.read()


def test_runner_lock_skips_a_run_another_runner_holds(tmp_path):
    log_dir = str(tmp_path)
    lock = run_grid.acquire_lock(log_dir)
    assert lock is not None
    assert run_grid.acquire_lock(log_dir) is None  # held by a live runner (this one)
    lock.release()
    # Another runner, a real process, holds it; once it is killed (SIGKILL: no clean-up) the lock is free.
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from benchmarks import run_grid; "
         f"assert run_grid.acquire_lock({log_dir!r}); print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        assert run_grid.acquire_lock(log_dir) is None
        with open(os.path.join(log_dir, run_grid.LOCK_FILE)) as file:
            assert int(file.read()) == holder.pid
    finally:
        holder.kill()
        holder.wait()
    lock = run_grid.acquire_lock(log_dir)  # the killed runner's lock is taken, its file reused
    assert lock is not None
    with open(os.path.join(log_dir, run_grid.LOCK_FILE)) as file:
        assert int(file.read()) == os.getpid()
    lock.release()
    # Many threads at once on a free lock (the runner's --jobs): exactly one gets it.
    with ThreadPoolExecutor(8) as pool:
        locks = list(pool.map(lambda _: run_grid.acquire_lock(log_dir), range(8)))
    assert sum(lock is not None for lock in locks) == 1
    next(lock for lock in locks if lock is not None).release()
    runs_dir = str(tmp_path / "runs")
    run = _tiny_runs()[0]
    os.makedirs(os.path.join(runs_dir, run.key))
    assert run_grid.acquire_lock(os.path.join(runs_dir, run.key))
    status = run_grid.execute(run, runs_dir, str(tmp_path / "results"))
    assert status.startswith("skipped") and not os.path.exists(os.path.join(runs_dir, run.key, "train.log"))


def _write_result(directory, timesteps, wall_seconds, eval_seconds):
    os.makedirs(directory, exist_ok=True)
    with open(os.path.join(directory, "summary.json"), "w") as file:
        json.dump({"timesteps": timesteps, "wall_seconds": wall_seconds, "eval_seconds": eval_seconds}, file)


def test_runner_estimates_an_ensemble_from_its_her_twin_times_its_measured_cost(tmp_path):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    authors = Run("MazeB-v0", curriculum="vds", ensemble_preset="authors-maze", seed=0, series="0.6")
    # Finished HER runs at 0.009 and 0.011 s per step (median: 0.011), OMEGA at 0.05: the four ddpg runs' median is
    # 0.05, HER's 0.011.
    for seed, wall in ((0, 800.0), (1, 1000.0)):
        _write_result(run_grid.result_dir(Run("MazeB-v0", seed=seed, series="0.6"), results_dir), 100_000, wall, 100.0)
    for seed in (0, 1):
        omega = Run("MazeB-v0", curriculum="omega", seed=seed, series="0.6")
        _write_result(run_grid.result_dir(omega, results_dir), 100_000, 4900.0, 100.0)
    assert run_grid.estimated_seconds(authors, runs_dir, results_dir) == pytest.approx(5000.0)
    # benchmarks.cost measured the authors' ensemble at 1.5x HER's wall-clock with a 0.6 version (and at 9x with
    # 0.5.6, another series): the run is HER's pace times 1.5.
    fields = ("sb3_vds", "curriculum", "algo", "env", "vec_env", "timesteps", "ensemble_preset", "ratio", "command")
    row = {"sb3_vds": "0.6.0", "curriculum": "vds", "algo": "ddpg", "env": "MazeB-v0", "vec_env": "dummy",
           "timesteps": "10000", "ensemble_preset": "authors-maze", "ratio": "1.5",
           "command": "python -m benchmarks.cost"}  # fmt: skip
    with open(os.path.join(results_dir, "cost.csv"), "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=fields)
        writer.writeheader()
        writer.writerows([row, {**row, "sb3_vds": "0.5.6", "ratio": "9"}])
    assert run_grid.estimated_seconds(authors, runs_dir, results_dir) == pytest.approx(1650.0)
    # With a core left free for its worker the ensemble trains beside the policy: the longer part, here HER's (the
    # ensemble's share is 0.5), unless the run has two torch threads (no worker then); a share of 3 sets the pace.
    assert run_grid.estimated_seconds(authors, runs_dir, results_dir, spare_core=True) == pytest.approx(1100.0)
    assert run_grid.estimated_seconds(authors, runs_dir, results_dir, 2, spare_core=True) == pytest.approx(1650.0)
    with open(os.path.join(results_dir, "cost.csv"), "a", newline="") as file:
        csv.DictWriter(file, fieldnames=fields).writerow({**row, "ratio": "4"})
    assert run_grid.estimated_seconds(authors, runs_dir, results_dir, spare_core=True) == pytest.approx(3300.0)
    # Not for a configuration benchmarks.cost did not measure, nor once the method has finished runs of its own.
    assert run_grid.estimated_seconds(replace(authors, config="original-her"), runs_dir, results_dir) == pytest.approx(5000.0)
    _write_result(run_grid.result_dir(authors, results_dir), 100_000, 2900.0, 100.0)
    assert run_grid.estimated_seconds(replace(authors, seed=1), runs_dir, results_dir) == pytest.approx(3000.0)


def test_runner_time_budget_starts_only_the_runs_that_fit(tmp_path, capsys):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    her = Run("MazeB-v0", seed=3)  # 100k steps
    vds = Run("MazeB-v0", curriculum="vds", seed=3)
    assert run_grid.estimated_seconds(her, runs_dir, results_dir) is None
    # Finished HER runs at 0.009 and 0.011 s per step, evaluation included (median of two: the upper one),
    # VDS at 0.02.
    _write_result(run_grid.result_dir(Run("MazeB-v0", seed=0), results_dir), 100_000, 800.0, 100.0)
    _write_result(run_grid.result_dir(Run("MazeB-v0", seed=1), results_dir), 100_000, 1000.0, 100.0)
    _write_result(run_grid.result_dir(Run("MazeB-v0", curriculum="vds", seed=0), results_dir), 100_000, 1900.0, 100.0)
    assert run_grid.estimated_seconds(her, runs_dir, results_dir) == pytest.approx(1100.0)
    assert run_grid.estimated_seconds(vds, runs_dir, results_dir) == pytest.approx(2000.0)
    # A variant with no finished run borrows the runs of its algorithm (both ddpg methods here, median 0.011);
    # another algorithm's runs do not estimate it. A checkpointed run needs only its rest.
    k5 = Run("MazeB-v0", curriculum="vds", seed=0, ensemble=(("ensemble_size", 5),))
    assert run_grid.estimated_seconds(k5, runs_dir, results_dir) == pytest.approx(1100.0)
    sac, sac_vds = Run("MazeB-v0", algo="sac", seed=0), Run("MazeB-v0", algo="sac", curriculum="vds", seed=0)
    assert run_grid.estimated_seconds(sac_vds, runs_dir, results_dir) is None
    _write_result(run_grid.result_dir(sac, results_dir), 100_000, 4000.0, 100.0)
    assert run_grid.estimated_seconds(sac_vds, runs_dir, results_dir) == pytest.approx(4100.0)
    assert run_grid.estimated_seconds(k5, runs_dir, results_dir) == pytest.approx(1100.0)
    shutil.rmtree(run_grid.result_dir(sac, results_dir))
    os.makedirs(os.path.join(runs_dir, vds.key, run_dir.CHECKPOINT_DIR))
    with open(os.path.join(runs_dir, vds.key, run_dir.CHECKPOINT_DIR, "meta.json"), "w") as file:
        json.dump({"timesteps": 75_000, "wall_seconds": 1400.0, "files": {}}, file)
    assert run_grid.estimated_seconds(vds, runs_dir, results_dir) == pytest.approx(500.0)
    # A run on 2 threads is estimated from the runs trained on 2 where there are any, from all the others if not.
    assert run_grid.estimated_seconds(her, runs_dir, results_dir, torch_threads=2) == pytest.approx(1100.0)
    two = run_grid.result_dir(Run("MazeB-v0", seed=2), results_dir)
    _write_result(two, 100_000, 500.0, 100.0)
    with open(os.path.join(two, "summary.json")) as file:
        summary = {**json.load(file), "command": "python -m sb3_vds.train --env MazeB-v0 --torch-threads 2"}
    with open(os.path.join(two, "summary.json"), "w") as file:
        json.dump(summary, file)
    assert run_grid.estimated_seconds(her, runs_dir, results_dir, torch_threads=2) == pytest.approx(600.0)
    assert run_grid.estimated_seconds(her, runs_dir, results_dir) == pytest.approx(1100.0)
    shutil.rmtree(two)
    # 600 s left: the HER run (about 1100 s) is not started, and nothing is written for it.
    deadline = time.time() + 600
    status = run_grid.execute(her, runs_dir, results_dir, deadline=deadline)
    assert status.startswith("not started MazeB-v0/ddpg+her/s3: needs about 18 min")
    assert not os.path.exists(os.path.join(runs_dir, her.key))
    fetch = Run("FetchReach-v4", seed=0)
    status = run_grid.execute(fetch, runs_dir, results_dir, deadline=deadline)
    assert "no finished FetchReach-v4 ddpg run" in status and status.endswith("(--stop-after needs no estimate)")
    with pytest.raises(SystemExit):
        run_grid.main(["--grid", "main-mazes", "--ray-address", "local", "--time-budget", "10"])
    assert "are for this machine's runs, not for Ray" in capsys.readouterr().err


def test_cost_benchmark_names_the_algorithm_it_measured(tmp_path, monkeypatch):
    from benchmarks import cost

    output = tmp_path / "cost.csv"
    # An older file's DDPG row, kept beside the new one, its columns renamed as sb3_vds 0.5.3 names them.
    # (and without the CPU and load columns of 0.6)
    old_fields = [
        {v: k for k, v in cost.RENAMED_COLUMNS.items()}.get(field, field)
        for field in cost.FIELDS
        if field not in ("cpu", "cpu_bfloat16", "other_running")
    ]
    assert "vds_seconds" in old_fields and "ensemble_update_seconds" in old_fields
    with open(output, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=old_fields)
        writer.writeheader()
        # sb3_vds < 0.5.2 wrote no curriculum column: VDS.
        old_row = {**dict.fromkeys(old_fields, "1"), "sb3_vds": "0.1.0", "algo": "ddpg", "curriculum": ""}
        writer.writerow({**old_row, "command": "python benchmarks/cost.py"})
    tiny = ["--timesteps", "120", "--vds-args", " ".join(TINY_NETS), "--output", str(output)]
    both = tmp_path / "both.csv"
    both.write_text("command,vds_seconds,curriculum_seconds\nx,1,1\n")
    with pytest.raises(ValueError, match=r"both\.csv's columns hold both 'vds_seconds' and 'curriculum_seconds'"):
        cost.main(["--env", "MazeA-v0", "--output", str(both)])
    assert cost.main(["--algo", "sac", "--env", "MazeA-v0", *tiny]) == 0
    with open(output, newline="") as file:
        rows = list(csv.DictReader(file))
    assert [row["algo"] for row in rows] == ["ddpg", "sac"] and list(rows[0]) == list(cost.FIELDS)
    assert rows[0]["curriculum_seconds"] == rows[0]["curriculum_update_seconds"] == "1"
    assert rows[1]["command"].startswith("python -m benchmarks.cost --algo sac --env MazeA-v0 --timesteps 120")
    assert float(rows[1]["her_seconds"]) > 0 and float(rows[1]["curriculum_update_seconds"]) > 0
    assert rows[1]["curriculum"] == "vds" and rows[1]["sb3_vds"] == report.__version__
    # The CPU it ran on, and the processes beside the pair (Linux says; the old row recorded neither).
    assert rows[1]["cpu"] == cost.cpu_model() != "" and rows[0]["cpu"] == rows[0]["other_running"] == ""
    assert rows[1]["cpu_bfloat16"] == cost.cpu_bfloat16() != "" and rows[0]["cpu_bfloat16"] == ""
    assert float(rows[1]["other_running"]) >= 0
    where = report._measured_where(rows[:2])
    measured = f"{rows[1]['cpu']} (bfloat16 instructions: {rows[1]['cpu_bfloat16']})"
    assert where.startswith(f"measured on {', '.join(sorted([measured, 'not recorded']))}; other processes")
    assert "(1 of 2 rows; the rest did not record it)" in where
    mega = ["--curriculum", "mega", "--env", "MazeA-v0", "--timesteps", "120", "--output", str(output)]
    assert cost.main(mega) == 0
    with open(output, newline="") as file:
        rows = list(csv.DictReader(file))
    assert rows[2]["curriculum"] == "mega" and rows[2]["ensemble_preset"] == ""
    assert rows[2]["command"] == "python -m benchmarks.cost --curriculum mega --env MazeA-v0 --timesteps 120 --vec-env dummy"
    # (Several pairs: test_cost_benchmark_reports_the_median_pair_of_its_repeats.)
    assert rows[1]["repeats"] == rows[2]["repeats"] == "1" and rows[1]["ratio_range"] == rows[2]["ratio_range"] == ""
    speed = [
        {"sb3_vds": report.__version__, "env": "MazeB-v0", "timesteps": "100", "method": method, "wall_seconds": "1",
         "steps_per_second": str(value), "relative_to_sb3": "1", "command": "python -m sb3_vds.train"}
        for method, value in (
            ("sb3 ddpg+her", 100.0), ("sb3_vds ddpg+her", 120.0), ("sb3_vds ddpg+her+vds, spare core", 114.0)
        )
    ]  # fmt: skip
    monkeypatch.setattr(report, "read_result_rows", lambda name: {"cost.csv": rows, "speed.csv": speed}.get(name, []))
    lines = report.cost_section()
    # The current version's rows (SAC, MEGA) apart from the older row; MEGA's goal choice counts its fits.
    current = next(i for i, line in enumerate(lines) if line.startswith(f"sb3_vds {report.__version__}, measured on "))
    assert lines[current] == f"sb3_vds {report.__version__}, {report._measured_where(rows[1:])}:"
    earlier = next(i for i, line in enumerate(lines) if line.startswith("Earlier versions"))
    assert [line.split(" | ")[1:3] for line in lines[current:earlier] if line.startswith(f"| {report.__version__} ")] == [
        ["vds", "sac"],
        ["mega", "ddpg"],
    ]
    assert any(line.startswith("| 0.1.0 | vds | ddpg |") for line in lines[earlier:])
    assert (
        lines.count(
            "| sb3_vds | env | steps | method | wall-clock s | env steps/s | relative to plain SB3 | relative to sb3_vds HER |"
        )
        == 1
    )
    assert any(line.endswith("| 114.0 | 1 | 0.950 |") for line in lines)


def test_cost_benchmark_reports_the_median_pair_of_its_repeats(tmp_path, monkeypatch):
    from benchmarks import cost

    # Pairs of known seconds in place of the trained ones (test_cost_benchmark_names_the_algorithm_it_measured
    # trains real pairs): HER 10 s each; the curriculum runs 15, 12 and 20 s, so ratios 1.5, 1.2 and 2.0.
    seconds = iter([15.0, 12.0, 20.0, 15.0, 12.0])
    calls = []

    def pair(env_id, timesteps, ensemble_preset, vec_env, extra, vds_args, algo, curriculum):
        calls.append((env_id, timesteps, curriculum))
        vds_seconds = next(seconds)
        counters = {f"curriculum_{name}_seconds": vds_seconds / 10 for name in ("update", "scoring", "candidates", "set_goal")}
        return {"wall_seconds": 10.0}, {"wall_seconds": vds_seconds, **counters}, float(len(calls))

    monkeypatch.setattr(cost, "_pair", pair)
    output = tmp_path / "cost.csv"
    command = ["--curriculum", "mega", "--env", "MazeB-v0", "--timesteps", "50", "--vec-env", "dummy", "--repeats", "3"]
    assert cost.main([*command, "--output", str(output)]) == 0
    assert calls == [("MazeB-v0", 50, "mega")] * 3
    (row,) = cost.read_rows(str(output))
    # The median pair's seconds and breakdown, the range of all three, the others beside them on average.
    assert (row["ratio"], row["curriculum_seconds"], row["her_seconds"]) == ("1.5", "15.0", "10.0")
    assert row["curriculum_update_seconds"] == row["scoring_seconds"] == "1.5"
    assert (row["repeats"], row["ratio_range"], row["other_running"]) == ("3", "1.200-2.000", "2.0")
    assert row["command"] == " ".join(["python", "-m", "benchmarks.cost", *command])
    # Of two pairs, the lower ratio (12 s): a median pair is one that was measured, never an average of two.
    two = cost.measure("MazeB-v0", 50, "default", "dummy", curriculum="mega", repeats=2)
    assert (two["ratio"], two["ratio_range"], two["repeats"]) == (1.2, "1.200-1.500", 2)
    monkeypatch.setattr(report, "read_result_rows", lambda name: {"cost.csv": [row]}.get(name, []))
    assert any("| 1.5 (pairs 1.200-2.000, median of 3) |" in line for line in report.cost_section())


def test_a_cost_measurement_replaces_only_its_own_version_and_cpu(tmp_path, monkeypatch):
    from benchmarks import cost

    output = tmp_path / "cost.csv"
    command = "python -m benchmarks.cost --env MazeB-v0 --timesteps 10000 --ensemble-preset default --vec-env dummy"
    row = {**dict.fromkeys(cost.FIELDS, ""), "command": command, "ratio": "1.1"}
    old = [
        {**row, "sb3_vds": "0.5.3", "ratio": "1.158"},  # another version: stays
        {**row, "sb3_vds": report.__version__, "cpu": "Other CPU", "ratio": "1.3"},  # another machine: stays
        {**row, "sb3_vds": report.__version__, "cpu": cost.cpu_model(), "ratio": "1.2"},  # this one: replaced
    ]
    with open(output, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=cost.FIELDS)
        writer.writeheader()
        writer.writerows(old)
    monkeypatch.setattr(cost, "measure", lambda *args, **kwargs: {**old[2], "ratio": "1.05"})
    assert cost.main(["--env", "MazeB-v0", "--output", str(output)]) == 0
    with open(output, newline="") as file:
        assert [(r["sb3_vds"], r["cpu"], r["ratio"]) for r in csv.DictReader(file)] == [
            ("0.5.3", "", "1.158"),
            (report.__version__, "Other CPU", "1.3"),
            (report.__version__, cost.cpu_model(), "1.05"),
        ]


def test_report_pairs_every_vds_variant_with_its_twins():
    from benchmarks.report import default_pairs

    methods = ["ddpg", "ddpg+vds", "ddpg+her", "ddpg+her+vds", "ddpg+her+vds[ensemble-size=5]", "ddpg+her[sb3]", "sac+her+vds"]
    assert default_pairs(methods) == [
        ("ddpg+her", "ddpg+her+vds"),
        ("ddpg+her", "ddpg+her+vds[ensemble-size=5]"),
        ("ddpg+her+vds", "ddpg+her+vds[ensemble-size=5]"),
        ("ddpg", "ddpg+vds"),
        ("sac+her", "sac+her+vds"),
    ]


def test_report_verdict_pairs_seeds_and_names_the_unpaired():
    from benchmarks.report import verdict

    data = {
        "ddpg+her": {"area": {0: 0.1, 1: 0.3}, "wall": {0: 10.0, 1: 10.0}},
        "ddpg+her+vds": {"area": {0: 0.3, 1: 0.4, 2: 0.9, 3: 0.5}, "wall": {0: 12.0, 1: 11.0, 2: 10.0, 3: 10.0}},
    }
    text, leader = verdict(data, "ddpg+her", "ddpg+her+vds")[:2]
    assert leader is None and text.startswith("**2 paired seeds: no verdict yet**")
    # Where the grid itself defines fewer than 3 paired seeds, no verdict will ever come: it says so.
    planned = {"ddpg+her": {0, 1}, "ddpg+her+vds": {0, 1, 2, 3}}
    assert verdict(data, "ddpg+her", "ddpg+her+vds", defined=planned).text.startswith(
        "**2 paired seeds: no verdict** (the grid defines 2; a verdict needs 3)"
    )
    planned["ddpg+her"] |= {3}
    assert "no verdict yet" in verdict(data, "ddpg+her", "ddpg+her+vds", defined=planned).text
    data["ddpg+her"]["area"][3] = 0.4
    data["ddpg+her"]["wall"][3] = 10.0
    text, leader = verdict(data, "ddpg+her", "ddpg+her+vds")[:2]
    assert leader == "ddpg+her+vds"
    assert text.startswith("**ddpg+her+vds ahead**: ddpg+her+vds minus ddpg+her")
    assert "+0.133 (95% bootstrap [+0.100, +0.200], 3 paired seeds; per seed s0 +0.200, s1 +0.100, s3 +0.100)" in text
    assert "wall-clock ratio 1.10x" in text
    assert text.endswith("Finished but not compared until their twins finish: ddpg+her+vds s2.")
    # s2's twin is not in the grid (a run shared with another grid): it will never be compared here.
    grid_seeds = {"ddpg+her": {0, 1, 3}, "ddpg+her+vds": {0, 1, 2, 3}}
    twinless = verdict(data, "ddpg+her", "ddpg+her+vds", defined=grid_seeds).text
    assert twinless.endswith("(these runs did not always share the machine alike; the cost section measures the "
                             "ratio side by side). Finished, with no twin in this grid: ddpg+her+vds s2.")  # fmt: skip
    data["ddpg+her+vds"]["area"] = {0: 0.11, 1: 0.31, 3: 0.401}
    text, leader = verdict(data, "ddpg+her", "ddpg+her+vds")[:2]
    assert leader is None and text.startswith("**no clear difference** (every seed one way, by less than 0.02")
    # Ahead on every seed, but by no more than one seed's noise on one of them: the verdict says which.
    data["ddpg+her+vds"]["area"] = {0: 0.2, 1: 0.305, 3: 0.5}
    assert verdict(data, "ddpg+her", "ddpg+her+vds").text.startswith(
        "**ddpg+her+vds ahead** (by no more than one seed's noise, 0.01, on s1)"
    )
    # The runs that chose the defaults say so, with the difference on the other seeds alone.
    data["ddpg+her"]["area"][4] = 0.5
    data["ddpg+her"]["wall"][4] = 10.0
    data["ddpg+her+vds"]["area"][4] = 0.45
    data["ddpg+her+vds"]["wall"][4] = 10.0
    selected = verdict(data, "ddpg+her", "ddpg+her+vds", env="MazeB-v0")
    text = selected.text
    assert selected.chose == (0, 1)  # of SELECTION_SEEDS' 0-2, the paired ones: s2 has no twin here
    assert text.endswith(
        "ddpg+her+vds's s0, s1 chose VDSCallback's defaults; the other seeds alone: +0.025 (s3 +0.100, s4 -0.050)."
    )
    elsewhere = verdict(data, "ddpg+her", "ddpg+her+vds", env="MazeA-v0")
    assert "chose" not in elsewhere.text and elsewhere.chose == ()
    data["ddpg+her+vds"]["area"] = {2: 0.9}
    assert verdict(data, "ddpg+her", "ddpg+her+vds") is None


def test_report_verdict_on_part_of_the_grids_pairs_is_interim():
    from benchmarks.report import verdict

    base = {"area": {s: 0.5 for s in range(4)}, "wall": {}}
    data = {"ddpg+her": base, "ddpg+her+vds": {"area": {s: 0.6 + 0.01 * s for s in range(4)}, "wall": {}}}
    defined = {"ddpg+her": set(range(5)), "ddpg+her+vds": set(range(5))}
    interim = verdict(data, "ddpg+her", "ddpg+her+vds", defined=defined)
    # Ahead on 4 of 5 pairs: shown, but no leader until the fifth finishes.
    assert interim.headline == "**interim, 4 of 5 paired seeds:** **ddpg+her+vds ahead**" and interim.leader is None
    final = verdict(data, "ddpg+her", "ddpg+her+vds", defined={m: set(range(4)) for m in data})
    assert final.headline == "**ddpg+her+vds ahead**" and final.leader == "ddpg+her+vds"


def test_report_names_waiting_comparisons_and_pairs_unreachable_shares():
    from benchmarks.report import pending, share_difference

    data = {
        "ddpg+her": {"area": {0: 0.5}, "unreachable": {0: 0.25, 1: 0.24, 2: 0.26}},
        "ddpg+her+vds": {"area": {0: 0.6}, "unreachable": {0: 0.20, 1: 0.21, 2: 0.19}},
    }
    pairs = [
        ("ddpg+her", "ddpg+her+vds"),
        ("ddpg+her", "ddpg+her+vds[ensemble-size=5]"),
        ("ddpg+her+vds", "ddpg+her+vds[ensemble-size=5]"),
    ]
    assert (
        pending(data, pairs)
        == "**no verdict yet** for the comparisons of ddpg+her+vds[ensemble-size=5]: none of its runs has finished."
    )
    assert pending(data, pairs[:1]) is None
    text = share_difference(data, "ddpg+her", "ddpg+her+vds")
    assert text.startswith("Unreachable share, ddpg+her+vds minus ddpg+her: -0.050 (95% bootstrap [-0.070, -0.030]")
    assert text.endswith("3 paired seeds): ddpg+her+vds chose fewer unreachable goals.")
    # One seed says nothing yet, as with the verdicts.
    one = {method: {**d, "unreachable": {0: d["unreachable"][0]}} for method, d in data.items()}
    assert share_difference(one, "ddpg+her", "ddpg+her+vds").endswith(", 1 paired seed): no verdict yet.")
    # Three of the grid's five pairs: the figures, marked interim, with no claim.
    five = {"ddpg+her": {0, 1, 2, 3, 4}, "ddpg+her+vds": {0, 1, 2, 3, 4}}
    assert share_difference(data, "ddpg+her", "ddpg+her+vds", defined=five).endswith(
        "3 paired seeds): interim, 3 of 5 paired seeds: ddpg+her+vds chose fewer unreachable goals."
    )
    # Every seed one way, but by less than twice one seed's noise: not called fewer.
    close = {**data, "ddpg+her+vds": {**data["ddpg+her+vds"], "unreachable": {0: 0.24, 1: 0.23, 2: 0.25}}}
    assert share_difference(close, "ddpg+her", "ddpg+her+vds").endswith(
        "3 paired seeds): no clearly different share (every seed one way, by less than 0.02 on average)."
    )
    data["ddpg+her"]["unreachable"] = {0: 0.0, 1: 0.0, 2: 0.0}
    assert share_difference(data, "ddpg+her", "ddpg+her+vds") is None  # no unreachable goal in this env


def _fake_result(results_dir, run, rows, **summary):
    directory = run_grid.result_dir(run, results_dir)
    os.makedirs(directory)
    with open(os.path.join(directory, "evaluations.csv"), "w") as file:
        file.write("timesteps,success_rate,wall_seconds\n" + "".join(f"{t},0.5,{w}\n" for t, w in rows))
    with open(os.path.join(directory, "summary.json"), "w") as file:
        json.dump({"timesteps": rows[-1][0], "wall_seconds": rows[-1][1], "eval_seconds": 0.0, **summary}, file)


def test_a_grid_reads_a_run_through_its_final_evaluation_at_its_own_budget(tmp_path):
    results_dir = str(tmp_path)
    # Rollouts of 1.2k steps: a run trained to 1000 stops, and evaluates last, at 1200.
    rounded = Run("MazeA-v0", seed=0, timesteps=1000)
    _fake_result(results_dir, rounded, [(600, 1.0), (1200, 2.0)], command="python -m sb3_vds.train --timesteps 1000")
    assert [row["timesteps"] for row in run_grid.read_evaluations(rounded, results_dir)] == [600, 1200]
    # A run trained on to 2400 (first to 1000), read at 1000 by the grid that stopped it there, and at 600 by none.
    continued = Run("MazeA-v0", seed=1, timesteps=1000)
    earlier = [{"timesteps": 1200, "command": "python -m sb3_vds.train --timesteps 1000"}]
    rows = [(600, 1.0), (1200, 2.0), (1800, 3.0), (2400, 4.0)]
    _fake_result(results_dir, continued, rows, command="python -m sb3_vds.train --timesteps 2400", earlier_commands=earlier)
    assert [row["timesteps"] for row in run_grid.read_evaluations(continued, results_dir)] == [600, 1200]
    never = replace(continued, timesteps=1500)
    assert [row["timesteps"] for row in run_grid.read_evaluations(never, results_dir)] == [600, 1200]


def test_report_time_table_counts_each_run_once_and_lists_other_runs(tmp_path):
    from benchmarks.report import other_runs_section, time_section

    results_dir = str(tmp_path)
    short, other = Run("MazeA-v0", seed=0, timesteps=200), Run("MazeA-v0", seed=1, timesteps=200)
    longer = Run("MazeA-v0", seed=0, timesteps=400)
    _fake_result(results_dir, longer, [(200, 1800.0), (400, 5400.0)])
    _fake_result(results_dir, other, [(200, 3600.0)])
    _fake_result(results_dir, Run("MazeA-v0", seed=7, timesteps=200), [(200, 60.0)], note="superseded")
    grids = {"short": [short, other], "again": [other], "long": [longer]}
    rows = [line for line in time_section(("short", "again", "long"), grids, results_dir) if line.startswith("| ")]
    # The continued run counts its first 200 steps (0.5 h) in "short" and its extra 1 h in "long".
    assert rows[1:] == [
        "| short | 2 of 2 | 2 | 1.5 | 0.0 |",
        "| again | 1 of 1 | 0 | 0.0 | 0.0 |",
        "| long | 1 of 1 | 0 | 1.0 | 0.0 |",
        "| all | 2 distinct | 2 | 2.5 | 0.0 |",
    ]
    assert other_runs_section(grids, results_dir)[-2] == "- `MazeA-v0/ddpg+her/s7`: 200 steps, 1.0 min. Superseded."


def test_report_verdicts_take_each_curriculum_twin_once_from_its_largest_grid(tmp_path):
    from benchmarks.report import curriculum_twins, env_tables, verdicts_section

    def pair(env, seeds, algo="ddpg"):
        return [Run(env, algo=algo, curriculum=c, seed=seed, timesteps=200) for seed in seeds for c in ("uniform", "vds")]

    grids = {
        "small": [
            *pair("MazeA-v0", range(3)),
            Run("MazeA-v0", curriculum="vds", ensemble=(("ensemble_size", 5),), timesteps=200),
        ],
        "large": pair("MazeA-v0", range(5))
        + [Run("MazeA-v0", curriculum="mega", seed=seed, timesteps=200) for seed in range(5)]
        + pair("MazeB-v0", range(2), algo="sac"),
        "vds-only": [Run("MazeC-v0", curriculum="vds", timesteps=200)],  # no HER twin: no comparison
        # Twins in another configuration, with an ensemble preset, and a curriculum with an option of its own that
        # no other OMEGA competes with (as parking's cutoff).
        "regime": [
            Run("MazeC-v0", curriculum=curriculum, config="original-her", ensemble_preset=preset, timesteps=200, mega=mega)
            for curriculum, preset, mega in (
                ("uniform", "default", ()),
                ("vds", "authors-maze", ()),
                ("omega", "default", (("step_reward", -0.5),)),
            )
        ],
    }
    order = ("small", "large", "vds-only", "regime")
    # Nothing finished yet: each twin from the later of the grids that define it; the ablation's variant in none.
    assert curriculum_twins(grids, order, str(tmp_path)) == [
        ("MazeA-v0", "ddpg+her", "ddpg+her+vds", "large"),
        ("MazeA-v0", "ddpg+her", "ddpg+her+mega", "large"),
        ("MazeB-v0", "sac+her", "sac+her+vds", "large"),
        ("MazeC-v0", "ddpg+her[original-her]", "ddpg+her+omega[original-her,step-reward=-0.5]", "regime"),
        ("MazeC-v0", "ddpg+her[original-her]", "ddpg+her+vds[original-her,authors-maze-ensemble]", "regime"),
    ]
    for run in grids["large"][-4:]:  # the SAC pair's 2 seeds, HER at 10 min a run, VDS at 12
        _fake_result(
            str(tmp_path), run, [(100, 300.0 + 60 * (run.curriculum == "vds")), (200, 600.0 + 120 * (run.curriculum == "vds"))]
        )
    rows = [line for line in verdicts_section(grids, order, str(tmp_path)) if line.startswith("| Maze")]
    assert rows == [
        "| MazeA-v0 | ddpg+her vs +vds | large | before 0.6 | 0 | | | | pending (0 of 10 runs finished) | |",
        "| MazeA-v0 | ddpg+her vs +mega | large | before 0.6 | 0 | | | | pending (0 of 10 runs finished) | |",
        "| MazeB-v0 | sac+her vs +vds | large | before 0.6 | 2 | 0.50 | 0.50 | +0.000 [+0.000, +0.000] "
        "| **2 paired seeds: no verdict** (the grid defines 2; a verdict needs 3) | 1.20x |",
        # A treatment whose name does not extend its twin's is named in full.
        "| MazeC-v0 | ddpg+her[original-her] vs ddpg+her+omega[original-her,step-reward=-0.5] | regime | before 0.6 "
        "| 0 | | | | pending (0 of 2 runs finished) | |",
        "| MazeC-v0 | ddpg+her[original-her] vs ddpg+her+vds[original-her,authors-maze-ensemble] | regime | before 0.6 "
        "| 0 | | | | pending (0 of 2 runs finished) | |",
    ]
    # Tables the caller read already (as main() passes them to every section) give the same rows.
    tables = {"large": env_tables(grids["large"], str(tmp_path))}
    assert [line for line in verdicts_section(grids, order, str(tmp_path), tables) if line.startswith("| Maze")] == rows


def test_report_baseline_choice_switches_only_when_the_challenger_is_ahead():
    from benchmarks.report import baseline_choice, verdict

    data = {
        "ddpg+her": {"area": {0: 0.30, 1: 0.20, 2: 0.10}, "wall": {0: 1.0, 1: 1.0, 2: 1.0}},
        "ddpg+her[paper]": {"area": {0: 0.10, 1: 0.05, 2: 0.90}, "wall": {0: 1.0, 1: 1.0, 2: 1.0}},
    }
    mixed = verdict(data, "ddpg+her[paper]", "ddpg+her")
    assert mixed.leader is None
    text = baseline_choice("ddpg+her", "ddpg+her[paper]", "main-fetchpush's runs", mixed)
    assert text.startswith("**Baseline choice**: main-fetchpush's runs use ddpg+her")
    assert text.endswith(
        "The comparison is inconclusive, though the mean leans to ddpg+her[paper] (+0.150): ddpg+her stays by the "
        "rule, not because it was shown the stronger."
    )
    data["ddpg+her[paper]"]["area"] = {0: 0.10, 1: 0.05, 2: 0.0}
    assert baseline_choice("ddpg+her", "ddpg+her[paper]", "x", verdict(data, "ddpg+her[paper]", "ddpg+her")).endswith(
        "and ddpg+her[paper] is not: ddpg+her is ahead."
    )
    data["ddpg+her[paper]"]["area"] = {0: 0.50, 1: 0.40, 2: 0.90}
    ahead = verdict(data, "ddpg+her[paper]", "ddpg+her")
    assert ahead.leader == "ddpg+her[paper]"
    text = baseline_choice("ddpg+her", "ddpg+her[paper]", "main-fetchpush's runs", ahead)
    assert "ddpg+her[paper] is ahead of ddpg+her, so main-fetchpush's runs must switch" in text
    assert "not made yet" in baseline_choice("ddpg+her", "ddpg+her[paper]", "x", None)


def test_report_default_choice_takes_the_best_ensemble_on_the_shared_seeds():
    from benchmarks.report import default_choice

    data = {
        "ddpg+her": {"area": {0: 0.9, 1: 0.9}},  # HER takes no part in the choice
        "ddpg+her+vds": {"area": {0: 0.6, 1: 0.7, 2: 0.0}},
        "ddpg+her+vds[updates-per-step=1]": {"area": {0: 0.5, 1: 0.6}},
    }
    text = default_choice("ddpg+her+vds", "judge-grid", data)
    # s2 is left out: the other ensemble has no run on it.
    assert text.startswith(
        "**Default choice** (mean success over evaluations on s0, s1: ddpg+her+vds 0.65, "
        "ddpg+her+vds[updates-per-step=1] 0.55): VDSCallback's defaults (ddpg+her+vds) have the highest and stay."
    )
    # The highest mean, but on two seeds no verdict: the defaults stay by the rule.
    data["ddpg+her+vds[updates-per-step=1]"]["area"] = {0: 0.8, 1: 0.6}
    for method in data:
        data[method]["wall"] = {}
    text = default_choice("ddpg+her+vds", "judge-grid", data)
    assert "ddpg+her+vds[updates-per-step=1] has the highest, but is not ahead of VDSCallback's defaults" in text
    # Ahead on the paired seeds (three, by 0.2 each): the defaults must switch.
    data["ddpg+her+vds"]["area"] = {0: 0.6, 1: 0.7, 2: 0.5}
    data["ddpg+her+vds[updates-per-step=1]"]["area"] = {0: 0.8, 1: 0.9, 2: 0.7}
    text = default_choice("ddpg+her+vds", "judge-grid", data)
    assert "ddpg+her+vds[updates-per-step=1] has the highest and is ahead of ddpg+her+vds, so VDSCallback's" in text
    assert text.endswith("must switch to it and judge-grid must be rerun.")
    assert "not made yet" in default_choice("ddpg+her+vds", "judge-grid", {"ddpg+her": data["ddpg+her"]})


def test_runner_stop_after_ends_a_run_resumably(tmp_path, monkeypatch):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run = _tiny_runs()[0]
    monkeypatch.setattr(run_grid, "run_command", lambda *args: [sys.executable, "-c", "import time; time.sleep(60)"])
    start = time.time()
    status = run_grid.execute(run, runs_dir, results_dir, stop_at=start + 1.0)
    assert 1.0 <= time.time() - start < 30
    assert status == f"stopped {run.key} at --stop-after: the next call resumes it from the start (no checkpoint yet)"
    assert not run_grid.is_finished(run, results_dir)
    lock = run_grid.acquire_lock(os.path.join(runs_dir, run.key))  # released for the next call
    assert lock is not None
    lock.release()
    assert run_grid.execute(run, runs_dir, results_dir, stop_at=time.time()) == f"not started {run.key}: past --stop-after"


#: A process that a signal kills, as a checkout without sb3_vds.tools.stopping ends.
_PLAIN_CHILD = "import os, time; os.write(2, b'ready\\n'); time.sleep(60)"


def _execute_until_signalled(run, runs_dir, results_dir, monkeypatch, child, group_too=False, times=1):
    """Run ``execute`` in a thread with a fake training process; once it is ready, signal the runner with SIGTERM
    ``times`` times (and the process too where ``group_too``: a signal to the runner's process group); return the
    runner's signals, the status, the seconds from the signal to the status, and the process's log."""
    monkeypatch.setattr(run_grid, "run_command", lambda *args: [sys.executable, "-c", child])
    signals = run_grid.RunnerSignals()
    log_path = os.path.join(runs_dir, run.key, "train.log")
    with ThreadPoolExecutor(1) as pool:
        future = pool.submit(run_grid.execute, run, runs_dir, results_dir, signals=signals)
        wait_for_line(log_path, b"ready")
        start = time.time()
        for _ in range(times):
            if group_too:
                (process,) = signals._training
                process.send_signal(signal.SIGTERM)
            signals._handle(signal.SIGTERM, None)  # what the runner's handler does on the signal
            time.sleep(0.2)
        status = future.result(timeout=90)
    with open(log_path) as log:
        return signals, status, time.time() - start, log.read()


@pytest.mark.parametrize("group_too", [False, True], ids=["runner-alone", "process-group"])
def test_runner_on_sigterm_stops_each_training_process_with_a_checkpoint_and_starts_no_run(tmp_path, monkeypatch, group_too):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run, other = _tiny_runs()
    signals, status, _, log = _execute_until_signalled(run, runs_dir, results_dir, monkeypatch, stopping_child(), group_too)
    # Asked to stop by the runner (SIGUSR1), whether or not the group's SIGTERM reached it too: it stopped after its
    # rollout, never aborted (as a second SIGTERM would make it).
    assert log.count("stopping after the rollout in progress,") == 1 and "aborting" not in log, log
    assert status == f"stopped {run.key} by SIGTERM: the next call resumes it from the start (no checkpoint yet)"
    assert not run_grid.is_finished(run, results_dir) and not signals._training
    refused = run_grid.execute(other, runs_dir, results_dir, signals=signals)
    assert refused == f"not started {other.key}: the runner received SIGTERM"


def test_runner_on_a_second_sigterm_kills_its_training_processes(tmp_path, monkeypatch):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run = _tiny_runs()[0]
    # A rollout of a minute: the first signal's stop would take that long, the second ends it at once.
    _, status, seconds, log = _execute_until_signalled(
        run, runs_dir, results_dir, monkeypatch, stopping_child(linger=60), times=2
    )
    assert seconds < 30 and "stopping after the rollout in progress" in log
    assert status == f"stopped {run.key} by SIGTERM: the next call resumes it from the start (no checkpoint yet)"


def test_runner_on_sigterm_stops_a_process_without_handlers(tmp_path, monkeypatch):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run = _tiny_runs()[0]
    _, status, seconds, _ = _execute_until_signalled(run, runs_dir, results_dir, monkeypatch, _PLAIN_CHILD)
    assert seconds < 30
    assert status == f"stopped {run.key} by SIGTERM: the next call resumes it from the start (no checkpoint yet)"


def test_runner_reports_a_process_killed_without_a_stop_as_failed(tmp_path, monkeypatch):
    # SIGKILL that the runner did not send (the OOM killer): a failure, not a stop.
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run = _tiny_runs()[0]
    monkeypatch.setattr(run_grid, "run_command", lambda *args: [sys.executable, "-c", "import os; os.kill(os.getpid(), 9)"])
    assert run_grid.execute(run, runs_dir, results_dir).startswith(f"FAILED (-9) {run.key}: see ")


def test_runner_command_on_sigterm_to_itself_stops_its_runs_and_exits_143(tmp_path, monkeypatch, capfd):
    # The command's own handler: SIGTERM to the runner's process alone reaches the training process through it.
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    runs = [replace(run, seed=99) for run in _tiny_runs()]  # main() asks the committed results whether it is done
    monkeypatch.setattr(run_grid, "GRIDS", {"tiny": runs})
    monkeypatch.setattr(run_grid, "execute", functools.partial(run_grid.execute, runs_dir=runs_dir, results_dir=results_dir))
    monkeypatch.setattr(run_grid, "collect", functools.partial(run_grid.collect, results_dir=results_dir))
    monkeypatch.setattr(run_grid, "run_command", lambda *args: [sys.executable, "-c", stopping_child()])
    log_path = os.path.join(runs_dir, runs[0].key, "train.log")

    def signal_when_ready():
        try:
            wait_for_line(log_path, b"ready")
        except AssertionError:
            return  # main() returns without it (the child gives up): the assertions below say so
        os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.getsignal(signal.SIGTERM)
    with ThreadPoolExecutor(1) as pool:
        pool.submit(signal_when_ready)
        assert run_grid.main(["--grid", "tiny", "--jobs", "1"]) == 143
    assert signal.getsignal(signal.SIGTERM) == previous
    out = capfd.readouterr()
    assert "run_grid: SIGTERM: no run starts after this" in out.err
    assert out.out.splitlines()[:2] == [
        f"stopped {runs[0].key} by SIGTERM: the next call resumes it from the start (no checkpoint yet)",
        f"not started {runs[1].key}: the runner received SIGTERM",
    ]


def _finishing_command(run, runs_dir, torch_threads=1):
    """A fake training command (for ``run_grid.run_command``): it writes the files of a finished run into the run's
    directory, at the run's budget."""
    script = (
        "import json, os, sys; d, steps = sys.argv[1], int(sys.argv[2]); "
        "open(os.path.join(d, 'evaluations.csv'), 'w').write('timesteps\\n'); "
        "json.dump({'timesteps': steps, 'wall_seconds': 1.0}, open(os.path.join(d, 'summary.json'), 'w'))"
    )
    return [sys.executable, "-c", script, os.path.join(runs_dir, run.key), str(run.timesteps)]


def test_runner_records_the_cpu_of_a_run_it_trained_whole(tmp_path, monkeypatch):
    # A training checkout whose summaries lack the CPU (series 0.6's pinned one): the runner adds the CPU it ran on,
    # but only to a run it trained from step 0; a run resumed from a checkpoint may have begun on another machine.
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run = _tiny_runs()[0]
    monkeypatch.setattr(run_grid, "run_command", _finishing_command)
    monkeypatch.setattr(run_grid, "cpu_model", lambda: "Test CPU 9000")
    assert run_grid.execute(run, runs_dir, results_dir).startswith("finished")
    assert run_grid.published_summary(run, results_dir)["cpu"] == "Test CPU 9000"
    other = _tiny_runs()[1]
    log_dir = os.path.join(runs_dir, other.key)
    os.makedirs(os.path.join(log_dir, run_dir.CHECKPOINT_DIR))
    with open(os.path.join(log_dir, run_dir.CHECKPOINT_DIR, "meta.json"), "w") as file:
        json.dump({"timesteps": 100, "wall_seconds": 1.0, "config": {}, "files": {}}, file)
    assert run_grid.execute(other, runs_dir, results_dir).startswith("finished")
    assert "cpu" not in run_grid.published_summary(other, results_dir)

    # Continued to a larger budget from the checkpoint at the published one: the first part's CPU stays where the
    # continuation ran on the same model, and none is recorded where it did not.
    def continued(published, longer, cpu):
        with open(os.path.join(runs_dir, published.key, run_dir.CHECKPOINT_DIR, "meta.json"), "w") as file:
            json.dump({"timesteps": published.timesteps, "wall_seconds": 1.0, "config": {}, "files": {}}, file)
        monkeypatch.setattr(run_grid, "cpu_model", lambda: cpu)
        assert run_grid.execute(longer, runs_dir, results_dir).startswith("finished")
        return run_grid.published_summary(longer, results_dir)

    os.makedirs(os.path.join(runs_dir, run.key, run_dir.CHECKPOINT_DIR))
    longer = replace(run, timesteps=2 * run.timesteps)
    assert continued(run, longer, "Test CPU 9000")["cpu"] == "Test CPU 9000"
    assert "cpu" not in continued(longer, replace(run, timesteps=3 * run.timesteps), "Other CPU")


def test_runner_records_the_commit_that_trained_a_run_whole(tmp_path, monkeypatch):
    # One code version per grid: a published run names the commit of the checkout that trained it from step 0, and
    # none where the runner cannot vouch for it (a part before its record, a changed sb3_vds/, two commits).
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    checkout = tmp_path / "pinned"
    (checkout / "sb3_vds").mkdir(parents=True)
    (checkout / "sb3_vds" / "__init__.py").write_text("")
    git = ["git", "-C", str(checkout), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "."], check=True)
    subprocess.run([*git, "commit", "-qm", "pinned"], check=True)
    head = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    assert run_grid.checkout_commit(str(checkout)) == head and run_grid.checkout_commit(str(tmp_path)) is None
    monkeypatch.setattr(run_grid, "run_command", _finishing_command)
    run, resumed = _tiny_runs()[:2]
    assert run_grid.execute(run, runs_dir, results_dir, checkout=str(checkout)).startswith("finished")
    assert run_grid.published_summary(run, results_dir)["code_commit"] == head
    # Continued to a larger budget with the same commit: still trained whole by it.
    meta = {"timesteps": run.timesteps, "wall_seconds": 1.0, "config": {}, "files": {}}
    os.makedirs(os.path.join(runs_dir, run.key, run_dir.CHECKPOINT_DIR))
    with open(os.path.join(runs_dir, run.key, run_dir.CHECKPOINT_DIR, "meta.json"), "w") as file:
        json.dump(meta, file)
    longer = replace(run, timesteps=2 * run.timesteps)
    assert run_grid.execute(longer, runs_dir, results_dir, checkout=str(checkout)).startswith("finished")
    assert run_grid.published_summary(longer, results_dir)["code_commit"] == head
    assert [entry["from_timesteps"] for entry in run_grid.read_code_segments(os.path.join(runs_dir, run.key))] == [
        0,
        run.timesteps,
    ]
    # Resumed from a checkpoint no record covers (an older runner trained its first part): no commit.
    os.makedirs(os.path.join(runs_dir, resumed.key, run_dir.CHECKPOINT_DIR))
    with open(os.path.join(runs_dir, resumed.key, run_dir.CHECKPOINT_DIR, "meta.json"), "w") as file:
        json.dump({**meta, "timesteps": 100}, file)
    assert run_grid.execute(resumed, runs_dir, results_dir, checkout=str(checkout)).startswith("finished")
    assert "code_commit" not in run_grid.published_summary(resumed, results_dir)
    # A checkout whose sb3_vds/ differs from its commit trains no commit's code.
    (checkout / "sb3_vds" / "__init__.py").write_text("changed = True\n")
    assert run_grid.checkout_commit(str(checkout)) == head + "+modified"
    assert run_grid.code_commit([{"from_timesteps": 0, "commit": head + "+modified"}]) is None
    assert run_grid.code_commit([{"from_timesteps": 0, "commit": head}, {"from_timesteps": 100, "commit": "other"}]) is None
    # A process that trained steps the next one trained again (stopped before a checkpoint) left nothing in the run.
    superseded = [{"from_timesteps": 0, "commit": "other"}, {"from_timesteps": 0, "commit": head}]
    assert run_grid.code_commit(superseded) == head
    redone = [*superseded, {"from_timesteps": 50, "commit": "x"}]
    assert run_grid.code_commit([*redone, {"from_timesteps": 50, "commit": head}]) == head
    assert run_grid.code_commit(redone) is None
    assert report.finished_commits([{"code_commit": head}, {}]) == (
        f"{head[:10]} for 1, none (not recorded, several commits or a modified checkout) for 1"
    )
    # An unreadable record warns and names no commit; the next process starts a new one.
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / run_grid.CODE_FILE).write_text("{")
    with pytest.warns(UserWarning, match=r"code\.json is unreadable .*: the run's summary will name no commit"):
        assert run_grid.read_code_segments(str(tmp_path / "broken")) == []


def test_runner_torch_threads_reach_the_training_process(tmp_path, monkeypatch, capsys):
    runs_dir, results_dir = str(tmp_path / "runs"), str(tmp_path / "results")
    run = _tiny_runs()[0]
    assert "--torch-threads" not in run_grid.run_command(run, runs_dir)  # the default keeps commands as they were
    assert run_grid.run_command(run, runs_dir, torch_threads=2)[-2:] == ["--torch-threads", "2"]
    seen = tmp_path / "seen.txt"
    recorded: list[int] = []

    def command(run, runs_dir, torch_threads=1):
        recorded.append(torch_threads)
        script = f"import os; open({str(seen)!r}, 'w').write(os.environ['OMP_NUM_THREADS']); raise SystemExit(3)"
        return [sys.executable, "-c", script]

    monkeypatch.setattr(run_grid, "run_command", command)
    status = run_grid.execute(run, runs_dir, results_dir, torch_threads=2)
    assert status.startswith(f"FAILED (3) {run.key}")
    assert recorded == [2] and seen.read_text() == "2"
    # A run resumed from a checkpoint keeps the threads it was trained with, whatever this call asks.
    os.makedirs(os.path.join(runs_dir, run.key, run_dir.CHECKPOINT_DIR))
    with open(os.path.join(runs_dir, run.key, run_dir.CHECKPOINT_DIR, "meta.json"), "w") as file:
        json.dump({"timesteps": 100, "wall_seconds": 1.0, "config": {"torch_threads": 1}, "files": {}}, file)
    run_grid.execute(run, runs_dir, results_dir, torch_threads=2)
    assert recorded == [2, 1] and seen.read_text() == "1"
    for argv, message in [
        (["--torch-threads", "0"], "argument --torch-threads: must be a positive integer, got 0"),
        (["--torch-threads", "2", "--ray-address", "local"], "--torch-threads are for this machine's runs"),
        (["--jobs", str(os.cpu_count()), "--torch-threads", "2"], "asks for more than this machine's"),
    ]:
        with pytest.raises(SystemExit):
            run_grid.main(["--grid", "ablation-her-vds", *argv])
        assert message in capsys.readouterr().err, message


def test_report_leaves_runs_with_more_cores_out_of_wall_clock_comparisons(tmp_path):
    from benchmarks.report import core_seconds, load, method_table, time_section, verdict, verdicts_section

    # A run trained alone on 2 threads held both cores: its time counts twice, and its wall-clock compares
    # with no one-core run's.
    alone = {"command": "python -m sb3_vds.train --env MazeA-v0 --torch-threads 2"}
    assert core_seconds({"wall_seconds": 10.0, "eval_seconds": 2.0, **alone}) == (20.0, 4.0)
    assert core_seconds({"wall_seconds": 10.0, "command": "python -m sb3_vds.train --env MazeA-v0"}) == (10.0, 0.0)
    results_dir = str(tmp_path)
    runs = [Run("MazeA-v0", curriculum=c, seed=seed, timesteps=200) for seed in range(3) for c in ("uniform", "vds")]
    for run in runs:
        vds = run.curriculum == "vds"
        on_two = vds and run.seed == 2
        wall = 1200.0 if on_two else 600.0 + 60.0 * vds
        _fake_result(results_dir, run, [(100, wall / 2), (200, wall)], **(alone if on_two else {}))
    lines, data = method_table("MazeA-v0", runs, results_dir)
    assert lines[3].endswith("| 11.0 [11.0, 11.0]; s2 on 2 threads: 20.0 |")
    assert data["ddpg+her+vds"]["wall"] == {0: 11.0, 1: 11.0}
    text = verdict(data, "ddpg+her", "ddpg+her+vds").text
    assert "wall-clock ratio 1.10x over s0, s1 (these runs" in text
    assert text.endswith("; left out of it: on s2 a twin trained on more than one thread.")
    # Twins trained by other sb3_vds versions (or CPUs) are not timed side by side either; an unrecorded one is.
    data["ddpg+her"]["machine"][1], data["ddpg+her+vds"]["machine"][1] = ("0.5.0", None), ("0.5.3", "AMD EPYC")
    data["ddpg+her"]["machine"][0], data["ddpg+her+vds"]["machine"][0] = ("0.5.3", None), ("0.5.3", "AMD EPYC")
    apart = verdict(data, "ddpg+her", "ddpg+her+vds")
    assert "wall-clock ratio 1.10x over s0 (" in apart.text and apart.text.endswith(
        "; left out of it: on s2 a twin trained on more than one thread; on s1 the twins were trained by other "
        "sb3_vds versions or CPUs."
    )
    data["ddpg+her+vds"]["wall"] = {}
    none = verdict(data, "ddpg+her", "ddpg+her+vds")
    assert np.isnan(none.ratio)
    assert none.text.endswith("; no wall-clock ratio: on s0, s1, s2 a twin trained on more than one thread.")
    rows = [line for line in time_section(("g",), {"g": runs}, results_dir) if line.startswith("| g ")]
    assert rows == [f"| g | 6 of 6 | 6 | {(3 * 600 + 2 * 660 + 2 * 1200) / 3600:.1f} | 0.0 |"]
    # A run continued past this budget on other threads is read with the command that produced this budget.
    longer = Run("MazeA-v0", seed=0, timesteps=100)
    assert run_grid.command_threads(load(longer, results_dir)[2]) == 1
    with open(os.path.join(run_grid.result_dir(longer, results_dir), "summary.json")) as file:
        summary = json.load(file)
    summary["earlier_commands"] = [{"timesteps": 100, "command": alone["command"]}]
    with open(os.path.join(run_grid.result_dir(longer, results_dir), "summary.json"), "w") as file:
        json.dump(summary, file)
    assert run_grid.command_threads(load(longer, results_dir)[2]) == 2
    # The verdicts table prints the ratio over the one-thread seeds, and n/a where there are none.
    rows = [line for line in verdicts_section({"g": runs}, ("g",), results_dir) if line.startswith("| MazeA")]
    assert rows[0].endswith("| 1.10x |")
    for run in runs:
        _fake_result(str(tmp_path / "alone"), run, [(100, 300.0), (200, 600.0)], **(alone if run.curriculum == "vds" else {}))
    rows = [line for line in verdicts_section({"g": runs}, ("g",), str(tmp_path / "alone")) if line.startswith("| MazeA")]
    assert rows[0].endswith("| n/a |")


def test_report_pairs_only_methods_their_grid_defines():
    # A pair naming a method its grid lacks would print "no verdict yet" for ever.
    for grid, pairs in [*report.PAIRS.items(), *report.EXTRA_PAIRS.items()]:
        methods = {run.method for run in GRIDS[grid]}
        assert pairs and all(set(pair) <= methods for pair in pairs), grid
    # Besides each against HER, the two precisions against each other.
    section = "\n".join(report.grid_section("member-precision-mazeb"))
    assert section.count("**no clear difference**") + section.count("ahead**") == 3, section
    assert f"{report._MEMBERS_BFLOAT16} minus {report._MEMBERS_FLOAT32}" in section


def test_report_describes_every_grid_from_data_without_versions_or_commits():
    import re

    from benchmarks.descriptions import DESCRIPTIONS

    assert set(DESCRIPTIONS) == set(GRIDS)
    for grid, description in DESCRIPTIONS.items():
        text = " ".join([description.question, *description.conditions, *description.caveats])
        assert not re.search(r"\b[0-9a-f]{7,40}\b", text), grid  # no commit
        assert not re.search(r"\b0\.\d+\.\d+\b|sb3_vds \d", text), grid  # no version: the summaries have them
    assert report.seed_range([3, 0, 1, 2, 4, 10, 12]) == "s0-4, s10, s12" and report.seed_range([5, 6]) == "s5, s6"
    assert [report.steps_name(n) for n in (500, 20_000, 663_000, 1_000_000, 2_500_000)] == ["500", "20k", "663k", "1M", "2.5M"]
    # The runs it shares, each named by the first grid (in report order) that has it.
    grids = {
        "first": [Run("MazeB-v0", seed=0), Run("MazeB-v0", curriculum="vds", seed=0)],
        "second": [Run("MazeB-v0", seed=0), Run("MazeB-v0", seed=1), Run("MazeC-v0", seed=0, timesteps=50_000)],
    }
    assert report.shared_sentences("second", grids, ("first", "second")) == [
        "Shared with first (1 run): `ddpg+her` on MazeB-v0 s0."
    ]
    assert report.setup_sentence(grids["second"]) == (
        "Runs: MazeB-v0 s0, s1 (100k steps, 100 evaluation episodes every 5k); MazeC-v0 s0 (50k steps, 100 evaluation "
        "episodes every 5k). Methods: `ddpg+her`."
    )
    # A grid's VDS runs cite the newest cost row of their env, preset and series; a row of another series, vec env
    # or with further ensemble options does not stand for them.
    row = {"sb3_vds": "0.6.0", "curriculum": "vds", "algo": "ddpg", "env": "MazeB-v0", "vec_env": "dummy",
           "timesteps": "10000", "ensemble_preset": "authors-maze", "ratio": "1.7", "ratio_range": "", "cpu": "AMD EPYC",
           "command": "python -m benchmarks.cost"}  # fmt: skip
    rows = [
        {**row, "ratio": "1.5"},
        row,
        {**row, "sb3_vds": "0.5.6", "ratio": "9"},
        {**row, "vec_env": "subproc", "ratio": "9"},
        {**row, "ratio": "9", "command": "python -m benchmarks.cost --vds-args '--ensemble-size 5'"},
    ]
    runs = [Run("MazeB-v0", curriculum="vds", ensemble_preset="authors-maze", series="0.6"), Run("MazeB-v0")]
    assert report.cost_sentences(runs, rows) == [
        "Cost measured side by side by `benchmarks.cost` (the cost section has the rows): VDS with the `authors-maze` "
        "ensemble 1.7x HER's wall-clock on MazeB-v0 (10k steps, sb3_vds 0.6.0, AMD EPYC)."
    ]
    earlier = report.cost_sentences([Run("MazeB-v0", curriculum="vds", ensemble_preset="authors-maze")], rows)
    assert len(earlier) == 1 and "9x HER's wall-clock on MazeB-v0 (10k steps, sb3_vds 0.5.6, AMD EPYC)" in earlier[0]
    assert report.cost_sentences([replace(runs[0], config="original-her")], rows) == []
    # Which CPU finished the runs, counted; summaries from before sb3_vds 0.6.0 did not record one.
    assert report.finished_cpus([{"cpu": "AMD EPYC"}, {}, {"cpu": "AMD EPYC"}]) == "AMD EPYC for 2, not recorded for 1"
    # What a version's training lacked is said where a grid has runs that finished with it.
    paragraph = report.description_lines("curricula-mazes", [{"sb3_vds_version": "0.4.1"}, {"sb3_vds_version": "0.5.2"}])[0]
    assert (
        "1 of its finished runs ended with sb3_vds 0.4.1, whose training differed: VDS's goals came one cycle late"
        in paragraph
    )
    assert "0.5.2" not in paragraph and "Shared with main-mazes (10 runs)" in paragraph


def test_ensemble_precision_benchmark_times_the_four_precisions_side_by_side(tmp_path, monkeypatch):
    from benchmarks import ensemble_precision

    # A tiny ensemble and actor: 2 updates of 2 x 4 transitions per cycle.
    tiny = {"ensemble_size": 2, "hidden_sizes": (8,), "batch_size": 4, "updates_per_step": 0.05}
    monkeypatch.setattr(ensemble_precision, "ENSEMBLE_PRESETS", {"tiny": tiny})
    monkeypatch.setattr(ensemble_precision, "NET_ARCH", (16,))
    output = tmp_path / "ensemble_precision.csv"
    command = "python -m benchmarks.ensemble_precision --env MazeB-v0 --ensemble-preset tiny --repeats 2"
    stale = {**dict.fromkeys(ensemble_precision.FIELDS, ""), "command": command, "cycle_seconds": "9"}
    with open(output, "w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=ensemble_precision.FIELDS)
        writer.writeheader()
        # Another version's row stays; this version's on this CPU is replaced.
        writer.writerows(
            [{**stale, "sb3_vds": "0.5.6"}, {**stale, "sb3_vds": report.__version__, "cpu": ensemble_precision.cpu_model()}]
        )
    args = ["--env", "MazeB-v0", "--ensemble-preset", "tiny", "--repeats", "2", "--output", str(output)]
    assert ensemble_precision.main(args) == 0
    rows = read_rows(output)
    assert [row["sb3_vds"] for row in rows] == ["0.5.6", *[report.__version__] * 4]
    new = rows[1:]
    assert [(row["actor_precision"], row["member_precision"]) for row in new] == list(ensemble_precision.PRECISIONS)
    assert {row["command"] for row in new} == {command} and new[0]["float32_over_this"] == "1.0"
    assert all(row["updates_per_cycle"] == "2" and row["rows_per_member"] == "4" and row["repeats"] == "2" for row in new)
    for row in new:
        low, high = map(float, row["cycle_seconds_range"].split("-"))
        assert 0 < low <= float(row["cycle_seconds"]) <= high
    monkeypatch.setattr(report, "read_result_rows", lambda name: new if name == "ensemble_precision.csv" else [])
    section = "\n".join(report.ensemble_precision_section())
    assert "| MazeB-v0 | tiny | 2 x 4 | bfloat16 | bfloat16 |" in section and f"`{command}`" in section
    bfloat16 = ensemble_precision.cpu_bfloat16()
    assert {row["cpu_bfloat16"] for row in new} == {bfloat16} and rows[0]["cpu_bfloat16"] == ""
    assert f"| {ensemble_precision.cpu_model()} (bfloat16 instructions: {bfloat16}) |" in section


def test_shadow_ensembles_train_and_score_as_the_chooser(tmp_path, monkeypatch):
    from benchmarks import shadow_ensembles

    tiny = {"ensemble_size": 2, "hidden_sizes": (8,), "batch_size": 8, "n_candidates": 32}
    monkeypatch.setattr(shadow_ensembles, "ENSEMBLE_PRESETS", {"tiny": tiny})
    monkeypatch.setattr(shadow_ensembles, "her_kwargs", lambda *args, **kwargs: tiny_ddpg_her())
    output = tmp_path / "shadow.csv"
    shadows = ["member_precision=float32", "member_precision=bfloat16", "init_seed=1"]
    args = ["--env", "MazeC-v0", "--timesteps", "400", "--ensemble-preset", "tiny", "--output", str(output)]
    assert shadow_ensembles.main([*args, *(word for text in shadows for word in ("--shadow", text))]) == 0
    chooser, same, low, other = read_rows(output)
    assert [row["ensemble"] for row in (chooser, same, low, other)] == ["chooser", *shadows]
    assert int(chooser["choices"]) > 0 and 0 < float(chooser["unreachable_candidates"]) < 1
    # A shadow of the same settings trains on the same batches and data: the chooser's numbers exactly.
    assert chooser["correlation_with_chooser"] == same["correlation_with_chooser"] == "1.0"
    assert same["unreachable_mass"] == chooser["unreachable_mass"]
    assert float(low["correlation_with_chooser"]) > float(other["correlation_with_chooser"])
    with pytest.raises(SystemExit):
        shadow_ensembles.main([*args, "--shadow", "member_precision"])
    with pytest.raises(ValueError, match=r"--shadow: unknown settings \['depth'\]"):
        shadow_ensembles.main([*args, "--shadow", "depth=2"])
    monkeypatch.setattr(report, "read_result_rows", lambda name: read_rows(output) if name == "shadow_ensembles.csv" else [])
    assert "| member_precision=bfloat16 |" in "\n".join(report.shadow_ensembles_section())
