"""``python -m sb3_vds.plot``: success curves over seeds with bootstrap intervals."""

import csv
import json
import shutil

import numpy as np

from sb3_vds.plot import bootstrap_interval, plot_runs
from sb3_vds.plot import main as plot_main
from sb3_vds.tools.run_dir import EVAL_FIELDS


def test_plot_writes_success_curves_with_intervals(tmp_path):
    for seed in range(3):
        for method, offset in (("ddpg+her", 0.0), ("ddpg+her+vds", 0.2)):
            run_dir = tmp_path / f"{method}_s{seed}"
            run_dir.mkdir()
            (run_dir / "summary.json").write_text(json.dumps({"method": method, "env": "MazeB-v0"}))
            with open(run_dir / "evaluations.csv", "w", newline="") as file:
                writer = csv.DictWriter(file, fieldnames=EVAL_FIELDS)
                writer.writeheader()
                for step in (5000, 10000):
                    writer.writerow(
                        dict(
                            timesteps=step, success_rate=offset + 0.1 * seed, success_rate_all=0, mean_return=0, wall_seconds=1
                        )
                    )
    output = tmp_path / "out" / "success.png"
    assert plot_main([str(path) for path in sorted(tmp_path.glob("ddpg*"))] + ["-o", str(output)]) == 0
    assert output.stat().st_size > 10_000
    stats = plot_runs([str(path) for path in sorted(tmp_path.glob("ddpg*"))], str(output), max_timesteps=5000)
    assert list(stats["ddpg+her"]["steps"]) == [5000]
    np.testing.assert_allclose(stats["ddpg+her+vds"]["mean"], [0.3])
    # Another env's run of the same method is a line of its own, not a fourth seed.
    other = tmp_path / "mazec_run"
    shutil.copytree(sorted(tmp_path.glob("ddpg+her+vds*"))[0], other)
    (other / "summary.json").write_text(json.dumps({"method": "ddpg+her+vds", "env": "MazeC-v0"}))
    stats = plot_runs([str(path) for path in sorted(tmp_path.glob("ddpg*"))] + [str(other)], str(output))
    assert sorted(stats) == ["MazeB-v0: ddpg+her", "MazeB-v0: ddpg+her+vds", "MazeC-v0: ddpg+her+vds"]
    low, high = bootstrap_interval(np.array([0.0, 0.1, 0.2]), np.random.default_rng(0))
    assert 0.0 <= low < 0.1 < high <= 0.2 + 1e-12
    assert bootstrap_interval(np.array([0.5]), np.random.default_rng(0)) == (0.5, 0.5)
