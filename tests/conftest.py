"""Shared test settings: tiny CLI budgets and networks, and small helpers."""

import atexit
import csv
import os
import runpy
import shutil
import sys
import tempfile
import time

import pytest

# SB3's logger makes an empty folder per ``learn()`` (``<tempdir>/SB3-<date>``) unless $SB3_LOGDIR names one (seven
# from test_ensemble_schedule.py alone). One folder per test process (its subprocesses inherit it), removed at exit.
if "SB3_LOGDIR" not in os.environ:
    os.environ["SB3_LOGDIR"] = tempfile.mkdtemp(prefix="sb3_vds-tests-sb3-log-")
    atexit.register(shutil.rmtree, os.environ["SB3_LOGDIR"], ignore_errors=True)

#: The repository's root.
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: A CLI run's smallest evaluation and quietest output.
TINY_CLI = ["--eval-episodes", "4", "--eval-envs", "2", "--no-progress-bar", "--no-tensorboard", "--verbose", "0"]
#: A tiny policy (actor and critics), on the command line: a CLI run's own cost, most of it at 3 x 256.
TINY_POLICY = ["--net-arch", "16"]
#: A tiny ensemble, on the command line.
TINY_ENSEMBLE = ["--ensemble-hidden-sizes", "8", "--ensemble-batch-size", "16", "--n-candidates", "32"]
#: A tiny policy and ensemble, on the command line.
TINY_NETS = [*TINY_POLICY, *TINY_ENSEMBLE]
#: The RL Zoo's tiny training: batches of 64 and 4 gradient steps per cycle (the confs' 256 or 1000 and 40 are most
#: of a tiny run's cost: 29 CPU seconds for the documented TQC FetchPush command at 300 steps, against 9).
TINY_ZOO = ["-params", "batch_size:64", "gradient_steps:4"]
#: How TINY_NETS reads in a method's name.
TINY_VARIANT = "net-arch=16,n-candidates=32,hidden-sizes=8,batch-size=16"


def run_as_main(words, monkeypatch, capsys):
    """``python WORDS`` run as ``__main__`` in this process (``-m module`` or a script), in the current directory:
    the same module's or script's code with the same ``sys.argv``. A process of its own would add only its start-up
    (torch's imports and torch._dynamo's, which every optimizer's creation pulls in: seconds each); the docs' commands
    and the examples' tests run this way, while ``python -m sb3_vds.train``, ``rl_zoo3.train`` and MazeA's and
    parking's VDS examples still run in processes of their own in test_sb3_goal_envs, test_run_safety, test_zoo and
    test_examples. Returns the exit status and the captured output."""
    module = words[1] if words[0] == "-m" else None
    monkeypatch.setattr(sys, "argv", [module or words[0], *words[2 if module else 1 :]])
    if module:
        # As in a fresh process, the module is found by its file: an earlier import's entry (sb3_vds.train's is the
        # module it forwards to) stays out of runpy's way until the test ends.
        monkeypatch.delitem(sys.modules, module, raising=False)
    try:
        if module:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        else:
            runpy.run_path(words[0], run_name="__main__")
        status = 0
    except SystemExit as stop:
        status = 0 if stop.code is None else stop.code
    return status, capsys.readouterr()


def cli_refusal(argv, capsys):
    """What ``python -m sb3_vds.train ARGV`` prints when it refuses its arguments (exit status 2), run in this
    process (the CLI's own ``main``; a process of its own would add only torch's imports): its standard error."""
    from sb3_vds.tools import train

    with pytest.raises(SystemExit) as refusal:
        train.main(argv)
    assert refusal.value.code == 2
    return capsys.readouterr().err


def stopping_child(linger=1.0):
    """A fake training process (``python -c`` code) that stops on signals as sb3_vds.train does: the real
    ``StopOnSignals``, loaded alone (the package's import takes seconds), writes "ready" to stderr once its handlers
    are in place, waits for a stop request (giving up after 60 s with exit 99), finishes "the rollout in progress"
    (``linger`` seconds) and exits with 128 + the signal."""
    path = os.path.join(ROOT, "sb3_vds", "tools", "stopping.py")
    return (
        "import importlib.util, os, sys, time\n"
        f"spec = importlib.util.spec_from_file_location('stopping', {path!r})\n"
        "stopping = importlib.util.module_from_spec(spec); spec.loader.exec_module(stopping)\n"
        "with stopping.StopOnSignals() as signals:\n"
        "    os.write(2, b'ready\\n')\n"
        "    start = time.time()\n"
        "    while not signals.requested():\n"
        "        time.sleep(0.01)\n"
        "        if time.time() - start > 60: sys.exit(99)\n"
        f"    time.sleep({linger})\n"
        "sys.exit(128 + signals.received)"
    )


def wait_for_line(path, text, timeout=60.0):
    """Wait until the file ``path`` holds ``text`` (bytes); AssertionError after ``timeout`` seconds."""
    deadline = time.time() + timeout
    while not (os.path.exists(path) and text in open(path, "rb").read()):
        assert time.time() < deadline, f"{path} holds no {text!r} after {timeout} s"
        time.sleep(0.02)


def read_rows(path):
    """The rows of a CSV file, as dicts."""
    with open(path, newline="") as file:
        return list(csv.DictReader(file))


def tiny_ddpg_her(**overrides):
    """DDPG+HER settings with a 16-unit net and 4 gradient steps every 50 steps from step 100 (a few hundred
    steps take a fraction of a second); ``overrides`` replace or add settings."""
    from stable_baselines3 import HerReplayBuffer

    settings = dict(
        policy="MultiInputPolicy",
        policy_kwargs=dict(net_arch=[16]),
        learning_starts=100,
        batch_size=32,
        train_freq=(50, "step"),
        gradient_steps=4,
        buffer_size=2_000,
        replay_buffer_class=HerReplayBuffer,
    )
    return {**settings, **overrides}
