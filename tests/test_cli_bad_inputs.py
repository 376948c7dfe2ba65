"""Bad input to ``python -m sb3_vds.train``: every row exits with status 2 and one line (no traceback) that names
the option or file and the fix, and a damaged run directory is left as it was."""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable
from typing import Any

import pytest
from conftest import TINY_CLI, TINY_NETS, TINY_POLICY, TINY_VARIANT

from sb3_vds import train
from sb3_vds.tools.naming import format_method

#: A finished two-checkpoint run that the rows below copy and damage.
BASE = ["--env", "MazeA-v0", "--curriculum", "vds", "--timesteps", "200", "--eval-freq", "100", *TINY_CLI, *TINY_NETS]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory: Any) -> str:
    log_dir = str(tmp_path_factory.mktemp("base") / "run")
    assert train.main([*BASE, "--log-dir", log_dir]) == 0
    return log_dir


def _copy(base: str, root: Any, damage: Callable[[str], None] | None = None) -> str:
    log_dir = str(root / "copy")
    shutil.copytree(base, log_dir)
    if damage is not None:
        damage(log_dir)
    return log_dir


def _truncate(name: str) -> Callable[[str], None]:
    def damage(log_dir: str) -> None:
        path = os.path.join(log_dir, "checkpoint", name)
        os.truncate(path, os.path.getsize(path) // 2)

    return damage


def _remove(*parts: str) -> Callable[[str], None]:
    def damage(log_dir: str) -> None:
        path = os.path.join(log_dir, *parts)
        shutil.rmtree(path) if os.path.isdir(path) else os.remove(path)

    return damage


def _write(name: str, text: str, mode: str = "w") -> Callable[[str], None]:
    def damage(log_dir: str) -> None:
        with open(os.path.join(log_dir, name), mode) as file:
            file.write(text)

    return damage


def _unfinished_start(log_dir: str) -> None:
    # A run stopped before its first checkpoint, whose run.json is damaged too.
    for name in ("checkpoint", "summary.json", "final_model.zip"):
        _remove(name)(log_dir)
    _write("run.json", "{not json")(log_dir)


def _edit_json(name: str, **changes: Any) -> Callable[[str], None]:
    """Set keys of a JSON file (``config__n_envs`` sets ``config["n_envs"]``)."""

    def damage(log_dir: str) -> None:
        path = os.path.join(log_dir, name)
        with open(path) as file:
            data = json.load(file)
        for key, value in changes.items():
            target = data
            *parents, last = key.split("__")
            for parent in parents:
                target = target[parent]
            target[last] = value
        with open(path, "w") as file:
            json.dump(data, file)

    return damage


def _unfinished_with(**changes: Any) -> Callable[[str], None]:
    # A run stopped before its first checkpoint, whose run.json was edited.
    def damage(log_dir: str) -> None:
        for name in ("checkpoint", "summary.json", "final_model.zip"):
            _remove(name)(log_dir)
        _edit_json("run.json", **changes)(log_dir)

    return damage


def _legacy_other_run(log_dir: str) -> None:
    # Runs of sb3_vds < 0.6 have no id: a checkpoint whose options differ from run.json's is another run's.
    _edit_json("run.json", run_id=None, seed=5)(log_dir)
    _edit_json("checkpoint/meta.json", config__run_id=None)(log_dir)


def _flip_byte(name: str) -> Callable[[str], None]:
    # The same size, another content: only the digest can tell.
    def damage(log_dir: str) -> None:
        path = os.path.join(log_dir, "checkpoint", name)
        with open(path, "r+b") as file:
            file.seek(os.path.getsize(path) // 2)
            byte = file.read(1)
            file.seek(-1, os.SEEK_CUR)
            file.write(bytes([byte[0] ^ 0xFF]))

    return damage


def _foreign_checkpoint_file(log_dir: str) -> None:
    with open(os.path.join(log_dir, "checkpoint", "mydata.bin"), "wb") as file:
        file.write(b"mine")


def _overwrite(damage: Callable[[str], None]) -> Callable[[str, Any], list[str]]:
    def build(base: str, root: Any) -> list[str]:
        return [*BASE, "--log-dir", _copy(base, root, damage), "--overwrite"]

    return build


def _resume(damage: Callable[[str], None] | None, *extra: str) -> Callable[[str, Any], list[str]]:
    def build(base: str, root: Any) -> list[str]:
        return [*BASE, "--timesteps", "300", "--log-dir", _copy(base, root, damage), "--resume", *extra]

    return build


def _new(*extra: str) -> Callable[[str, Any], list[str]]:
    def build(base: str, root: Any) -> list[str]:
        return [*BASE, "--log-dir", str(root / "new"), *extra]

    return build


def _a_file(base: str, root: Any) -> list[str]:
    path = root / "a_file"
    path.write_text("x")
    return [*BASE, "--log-dir", str(path)]


CLI_CASES: list[tuple[str, Callable[[str, Any], list[str]], str]] = [
    # Options
    ("unknown-env", _new("--env", "Nope-v0"), r"Unknown env 'Nope-v0': register it first \(import its package\)"),
    ("not-a-goal-env", _new("--env", "CartPole-v1"), r"needs a goal-conditioned env with Dict observations"),
    ("missing-gym-package", _new("--gym-packages", "no_such_pkg"), r"--gym-packages no_such_pkg: cannot import it"),
    ("one-member", _new("--ensemble-size", "1"), r"--ensemble-size 1: a disagreement needs at least 2 members"),
    (
        "sac-example-with-ddpg",
        _new("--config", "sb3-her-example"),
        r"--config sb3-her-example with --algo ddpg: .*DDPG's deterministic policy would not explore\. Use algo 'sac'",
    ),
    ("negative-updates", _new("--ensemble-updates-per-step", "-1"), r"--ensemble-updates-per-step -1\.0: must be a finite"),
    ("nan-updates", _new("--ensemble-updates-per-step", "nan"), r"--ensemble-updates-per-step nan: must be a finite"),
    ("negative-seed", _new("--seed", "-1"), r"argument --seed: must be 0 or more, got -1"),
    ("text-timesteps", _new("--timesteps", "abc"), r"argument --timesteps: must be a positive integer, got 'abc'"),
    ("zero-candidates", _new("--n-candidates", "0"), r"argument --n-candidates: must be a positive integer, got 0"),
    ("zero-hidden", _new("--ensemble-hidden-sizes", "0"), r"argument --ensemble-hidden-sizes: must be a positive integer"),
    ("zero-envs", _new("--n-envs", "0"), r"argument --n-envs: must be a positive integer, got 0"),
    (
        "goal-filter-for-vds",
        _new("--goal-filter", "goal-box"),
        r"--goal-filter: only --curriculum mega or omega has these settings, this run is --curriculum vds",
    ),
    (
        "unknown-goal-filter",
        _new("--curriculum", "mega", "--goal-filter", "table"),
        r"argument --goal-filter: invalid choice: 'table' \(choose from '?none'?, '?goal-box'?\)",
    ),
    (
        "unknown-curriculum",
        _new("--curriculum", "bogus"),
        r"--curriculum bogus: unknown curriculum; use one of uniform, vds, mega, omega",
    ),
    ("unknown-algo", _new("--algo", "ppo"), r"argument --algo: invalid choice: 'ppo'"),
    ("tau-too-large", _new("--tau", "5"), r"--tau 5\.0: the Polyak coefficient .* must be in \(0, 1\]"),
    (
        "ensemble-without-vds",
        _new("--curriculum", "uniform", "--ensemble-size", "5"),
        r"only --curriculum vds has an ensemble",
    ),
    (
        "heatmaps-off-the-mazes",
        _new("--env", "FetchReach-v4", "--heatmap-freq", "100"),
        r"--heatmap-freq 100: heatmaps map the goals of sb3_vds's 2-D mazes .* not FetchReach-v4: drop --heatmap-freq",
    ),
    (
        "unknown-option",
        _new("--ensemble-lr", "1"),
        r"unrecognized arguments: --ensemble-lr 1 \(see python -m sb3_vds.train --help\)",
    ),
    ("log-dir-is-a-file", _a_file, r"--log-dir .*a_file is a file, not a directory: pass a directory"),
    # Runs that would be lost or mixed
    (
        "new-run-over-results",
        lambda base, root: [*BASE, "--log-dir", _copy(base, root)],
        r"already holds a run: pass --resume",
    ),
    ("resume-and-overwrite", _resume(None, "--overwrite"), r"--resume continues the run .* pass one of them"),
    ("resume-other-eval-episodes", _resume(None, "--eval-episodes", "7"), r"--eval-episodes 7 differs from the checkpoint"),
    ("resume-other-algo", _resume(None, "--algo", "td3"), r"trained with --algo ddpg: pass that to continue the run"),
    ("resume-other-seed", _resume(None, "--seed", "1"), r"--seed 1 differs from the checkpoint"),
    ("resume-other-members", _resume(None, "--ensemble-size", "5"), r"--ensemble-size 5 differs from the checkpoint"),
    # Damaged run directories
    ("results-without-checkpoint", _resume(_remove("checkpoint")), r"holds results but no checkpoint; .* pass --overwrite"),
    (
        "corrupt-meta",
        _resume(_write("checkpoint/meta.json", "{bad")),
        r"not a complete checkpoint: its meta\.json is not valid JSON",
    ),
    (
        "empty-meta",
        _resume(_write("checkpoint/meta.json", "")),
        r"not a complete checkpoint: its meta\.json is not valid JSON",
    ),
    ("truncated-model", _resume(_truncate("model.zip")), r"model\.zip has \d+ bytes, not the \d+ it was written with"),
    ("truncated-buffer", _resume(_truncate("replay_buffer.pkl")), r"replay_buffer\.pkl has \d+ bytes, not the \d+"),
    ("truncated-random-state", _resume(_truncate("random_state.json")), r"random_state\.json has \d+ bytes, not the \d+"),
    ("missing-random-state", _resume(_remove("checkpoint", "random_state.json")), r"random_state\.json is missing; nothing"),
    (
        "tampered-buffer",
        _resume(_flip_byte("replay_buffer.pkl")),
        r"replay_buffer\.pkl does not match the SHA-256 digest its meta\.json records .* restore the checkpoint",
    ),
    ("resume-other-env", _resume(None, "--env", "MazeB-v0"), r"--env MazeB-v0 differs from the checkpoint .* --env MazeA-v0"),
    (
        "another-runs-checkpoint",
        _resume(_edit_json("run.json", run_id="0123abcd")),
        r"checkpoint was written by another run than the one .*run\.json records \(run [0-9a-f]+, not 0123abcd\)",
    ),
    (
        "another-legacy-runs-checkpoint",
        _resume(_legacy_other_run),
        r"was written by another run than the one .*run\.json records \(seed 0 \(run\.json: 5\)\)",
    ),
    (
        "meta-json-wrong-type",
        _resume(_edit_json("checkpoint/meta.json", config__n_envs="2")),
        r"meta\.json: its 'n_envs' is '2', not an integer: the file was edited or damaged",
    ),
    (
        "meta-json-text-timesteps",
        _resume(_edit_json("checkpoint/meta.json", timesteps="200")),
        r"meta\.json: its 'timesteps' is '200', not a int: the file was edited",
    ),
    (
        "run-json-wrong-type",
        _resume(_unfinished_with(seed="1")),
        r"run\.json: its 'seed' is '1', not an integer: the file was edited or damaged; restore it, or pass --overwrite",
    ),
    ("run-json-wrong-envs", _resume(_unfinished_with(n_envs="two")), r"run\.json: its 'n_envs' is 'two', not an integer"),
    (
        "overwrite-foreign-checkpoint-file",
        _overwrite(_foreign_checkpoint_file),
        r"checkpoint/mydata\.bin: not written by sb3_vds, in the run's checkpoint directory, which --overwrite replaces",
    ),
    (
        "missing-model",
        _resume(_remove("checkpoint", "model.zip")),
        r"checkpoint is not a complete checkpoint: model\.zip is missing",
    ),
    (
        "garbage-evaluation-row",
        _resume(_write("evaluations.csv", "garbage,row\n", "a")),
        r"evaluations\.csv, line 4: .* fix or delete",
    ),
    (
        "half-evaluation-row",
        _resume(_write("evaluations.csv", "300,0.5", "a")),
        r"evaluations\.csv, line 4: .*not a row of numbers",
    ),
    ("corrupt-run-json", _resume(_unfinished_start), r"run\.json \(the run's configuration\) is not valid JSON"),
]


@pytest.mark.parametrize("build, match", [case[1:] for case in CLI_CASES], ids=[case[0] for case in CLI_CASES])
def test_cli_bad_input(build: Callable[[str, Any], list[str]], match: str, base_run: str, tmp_path: Any, capfd: Any) -> None:
    argv = build(base_run, tmp_path)
    log_dir = argv[argv.index("--log-dir") + 1]
    before = sorted(os.listdir(log_dir)) if os.path.isdir(log_dir) else None
    with pytest.raises(SystemExit) as exit_info:
        train.main(argv)
    assert exit_info.value.code == 2
    err = capfd.readouterr().err
    lines = [line for line in err.strip().splitlines() if "Warning" not in line and not line.startswith("  ")]
    assert "Traceback" not in err and len(lines) == 1, err
    assert lines[0].startswith("python -m sb3_vds.train: error: ") and re.search(match, lines[0]), lines[0]
    if before is not None:
        assert sorted(os.listdir(log_dir)) == before  # a refused command deletes nothing


def test_cli_debug_shows_the_traceback(base_run: str, tmp_path: Any, capfd: Any) -> None:
    with pytest.raises(SystemExit):
        train.main([*BASE, "--log-dir", str(tmp_path / "run"), "--ensemble-size", "1", "--debug"])
    err = capfd.readouterr().err
    assert "Traceback" in err and "UsageError" in err


def test_cli_says_when_the_budget_is_not_whole_rollouts(tmp_path: Any, capfd: Any) -> None:
    log_dir = str(tmp_path / "run")
    uniform = ["--env", "MazeA-v0", "--curriculum", "uniform", "--eval-freq", "100", *TINY_CLI, *TINY_POLICY]
    assert train.main([*uniform, "--timesteps", "133", "--log-dir", log_dir]) == 0
    err = capfd.readouterr().err
    assert "--timesteps 133: SB3 trains whole rollouts of 100 steps" in err and "the run ends at 200" in err
    assert train.RunDirectory(log_dir).read_summary()["timesteps"] == 200


def test_resume_trains_a_run_stopped_before_its_first_checkpoint_again(base_run: str, tmp_path: Any, capfd: Any) -> None:
    log_dir = _copy(base_run, tmp_path)
    for name in ("checkpoint", "summary.json", "final_model.zip"):
        _remove(name)(log_dir)
    os.makedirs(os.path.join(log_dir, "checkpoint.tmp"))  # the first checkpoint, half-written
    assert train.main([*BASE, "--log-dir", log_dir, "--resume"]) == 0
    assert "stopped before its first checkpoint was complete: training it again from step 0" in capfd.readouterr().err
    assert train.RunDirectory(log_dir).read_evaluations()[-1]["timesteps"] == 200


def test_tensorboard_and_progress_bar_are_on_where_installed(monkeypatch: Any) -> None:
    import importlib.util

    base = ["--env", "MazeA-v0", "--log-dir", "unused"]

    def resolved(*extra: str) -> tuple[bool, bool]:
        args = train.build_parser().parse_args([*base, *extra])
        train.check_args(args)
        return args.tensorboard, args.progress_bar

    assert resolved() == (True, True)  # this environment has sb3_vds[extra]
    assert resolved("--no-tensorboard", "--no-progress-bar") == (False, False)
    # A plain `pip install sb3_vds` has neither: left out, they are off; asked for, the error says what to install.
    real_find_spec = importlib.util.find_spec
    absent = {"tensorboard", "tqdm", "rich"}
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in absent else real_find_spec(name, *a))
    assert resolved() == (False, False)
    install = r"pip install 'sb3_vds\[extra\]', or pass"
    with pytest.raises(ImportError, match=rf"--tensorboard needs tensorboard: {install} --no-tensorboard"):
        resolved("--tensorboard")
    with pytest.raises(ImportError, match=rf"--progress-bar needs tqdm, rich: {install} --no-progress-bar"):
        resolved("--progress-bar")


def test_resume_accepts_a_default_spelled_out(base_run: str, tmp_path: Any) -> None:
    # Left out when the run started, these took the ensemble's and the configuration's defaults: spelled out at those
    # values they train the same method, so the resume goes on (sb3_vds 0.5.5 refused them as differing).
    log_dir = _copy(base_run, tmp_path)
    spelled = ["--ensemble-size", "3", "--tau", "0.05", "--disagreement", "std", "--ensemble-updates-per-step", "0.5"]
    assert train.main([*BASE, "--log-dir", log_dir, "--resume", "--timesteps", "300", *spelled]) == 0
    with open(os.path.join(log_dir, "summary.json")) as file:
        assert json.load(file)["method"] == f"ddpg+her+vds[{TINY_VARIANT}]"
    assert [row["timesteps"] for row in train.RunDirectory(log_dir).read_evaluations()] == [100, 200, 300]


def test_a_resume_compares_the_method_not_the_spelling() -> None:
    parser = train.build_parser()

    def recorded(*options: str) -> dict[str, Any]:
        args = parser.parse_args(["--env", "MazeA-v0", *options])
        train.complete_args(args, None)
        return vars(args)

    def resumed(saved: dict[str, Any], *options: str) -> Any:
        args = parser.parse_args(["--env", "MazeA-v0", "--resume", *options])
        train.complete_args(args, saved)
        return train.method_from_args(args)

    paper = recorded("--ensemble-preset", "paper")
    assert format_method(resumed(paper, "--ensemble-hidden-sizes", "256", "256", "256", "--ensemble-batch-size", "1000")) == (
        "ddpg+her+vds[paper-ensemble]"
    )
    # The default preset's sizes are not the paper preset's: another method.
    with pytest.raises(
        train.UsageError, match=r"--ensemble-hidden-sizes 64 64 differs from the checkpoint .* trained with no"
    ):
        resumed(paper, "--ensemble-hidden-sizes", "64", "64")
    with pytest.raises(train.UsageError, match=r"--tau 0\.01 differs from the checkpoint"):
        resumed(recorded(), "--tau", "0.01")
    # The policy's sizes: the configuration's spelled out are the same method, others are not; a checkpoint of
    # sb3_vds < 0.6 recorded none (the configuration's).
    assert format_method(resumed(recorded(), "--net-arch", "256", "256", "256")) == "ddpg+her+vds"
    with pytest.raises(train.UsageError, match=r"--net-arch 64 differs from the checkpoint .* trained with no --net-arch"):
        resumed({key: value for key, value in recorded().items() if key != "net_arch"}, "--net-arch", "64")
    assert format_method(resumed(recorded("--net-arch", "64"), "--net-arch", "64")) == "ddpg+her+vds[net-arch=64]"
    # A run that chose a value keeps it: its own value spelled out is the same, the default is not.
    five = recorded("--ensemble-size", "5")
    assert format_method(resumed(five, "--ensemble-size", "5")) == "ddpg+her+vds[ensemble-size=5]"
    with pytest.raises(train.UsageError, match=r"--ensemble-size 3 differs from the checkpoint .* --ensemble-size 5"):
        resumed(five, "--ensemble-size", "3")
    # Settings a uniform run has no place for are refused, whatever their value.
    with pytest.raises(train.UsageError, match=r"--ensemble-size 3 differs from the checkpoint"):
        resumed(recorded("--curriculum", "uniform"), "--ensemble-size", "3")


def test_a_permission_denied_write_of_the_run_directory_is_a_write_error(tmp_path: Any, capfd: Any, monkeypatch: Any) -> None:
    import errno

    from sb3_vds.tools import run_dir
    from sb3_vds.tools.train import _is_write_error

    real_atomic_write = run_dir.atomic_write

    def refused(path: str, *args: Any, **kwargs: Any) -> None:
        if os.path.basename(path) == "evaluations.csv":
            raise OSError(errno.EACCES, "Permission denied", f"{path}.tmp")  # Python makes it a PermissionError
        real_atomic_write(path, *args, **kwargs)

    monkeypatch.setattr(run_dir, "atomic_write", refused)
    log_dir = str(tmp_path / "run")
    with pytest.raises(SystemExit) as stopped:
        train.main([*BASE, "--log-dir", log_dir])
    err = capfd.readouterr().err.strip().splitlines()
    # Exit status 1 and the one line of a refused write, as for a full disk or a read-only directory.
    assert stopped.value.code == 1, err
    assert err[-1].startswith(
        f"python -m sb3_vds.train: error: cannot write {log_dir}/evaluations.csv.tmp: Permission denied"
    ), err
    assert err[-1].endswith("make the directory writable or pass another --log-dir; nothing partial was left behind.")
    # A permission error outside the run directory (a module, an env's data file) stays a usage error.
    assert not _is_write_error(PermissionError(errno.EACCES, "Permission denied", "/etc/data.xml"), log_dir)
    assert _is_write_error(OSError(errno.ENOSPC, "No space left on device", "/elsewhere"), log_dir)


def test_background_updates_on_is_refused_where_the_worker_cannot_fork(tmp_path: Any, capfd: Any, monkeypatch: Any) -> None:
    from sb3_vds.tools import options
    from sb3_vds.tools.train import build_parser

    monkeypatch.setattr(options, "can_fork", lambda: False)
    log_dir = str(tmp_path / "run")
    with pytest.raises(SystemExit) as stopped:
        train.main([*BASE, "--log-dir", log_dir, "--background-updates", "on"])
    assert stopped.value.code == 2 and not os.path.exists(log_dir)
    assert (
        "--background-updates on trains the ensemble in a forked worker process, which needs Linux" in capfd.readouterr().err
    )
    # One member is refused for a disagreement, as VDSCallback refuses it, and taken for uniform goals.
    options.check_args(build_parser().parse_args(["--ensemble-size", "1", "--disagreement", "uniform"]))
    with pytest.raises(options.UsageError, match="only --disagreement uniform"):
        options.check_args(build_parser().parse_args(["--ensemble-size", "1", "--disagreement", "std"]))
