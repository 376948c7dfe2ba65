"""Every script in examples/ runs end to end (tiny budget) and prints its evaluation on uniform goals."""

import importlib
import os
import pathlib
import re
import subprocess
import sys

import pytest
from conftest import run_as_main

from sb3_vds.her.presets import ENV_DEFAULTS

EXAMPLES_DIR = pathlib.Path(__file__).resolve().parent.parent / "examples"
ROOT = EXAMPLES_DIR.parent


def example_name(env_id: str) -> str:
    """``HandManipulateBlockRotateXYZ-v1`` -> ``hand_manipulate_block_rotate_xyz``."""
    base = env_id.rsplit("-", 1)[0].replace("XYZ", "Xyz")
    return re.sub(r"(?<!^)(?=[A-Z])", "_", base).lower()


EXAMPLES = {env_id: EXAMPLES_DIR / f"{example_name(env_id)}.py" for env_id in ENV_DEFAULTS}
#: Examples of the env families sb3_vds supports but does not ship (their own settings: not of the shape above).
OTHER_EXAMPLES = {"parking-v0": EXAMPLES_DIR / "parking.py"}


def test_one_example_per_env_same_shape():
    assert sorted(EXAMPLES_DIR.glob("*.py")) == sorted([*EXAMPLES.values(), *OTHER_EXAMPLES.values()])
    shapes = set()
    for env_id, path in EXAMPLES.items():
        source = path.read_text()
        assert f'ENV_ID = "{env_id}"\n' in source
        assert f"T = {ENV_DEFAULTS[env_id].max_episode_steps}  # episode length\n" in source
        shape = source.replace(env_id, "<ENV>").replace(path.stem, "<NAME>")
        shapes.add(re.sub(r"\bT = \d+", "T = <T>", shape))
    # Standalone scripts, but the same script: only the env id and T differ.
    assert len(shapes) == 1


def _run_example(path: pathlib.Path, args: list[str]) -> str:
    """``python examples/<name>.py ARGS`` in a process of its own (as a user runs it); its standard output."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    result = subprocess.run([sys.executable, str(path), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


def _run_example_here(path: pathlib.Path, args: list[str], monkeypatch, capsys) -> str:
    """The same script run as ``__main__`` in this process (:func:`conftest.run_as_main`, from the repository): the
    examples are plain SB3 code behind a ``__main__`` guard. MazeA's example and parking's VDS one still run in a
    process of their own."""
    monkeypatch.chdir(ROOT)
    status, output = run_as_main([str(path), *args], monkeypatch, capsys)
    assert status == 0, output.err[-3000:]
    return output.out


EXAMPLE_ARGS = ["--timesteps", "300", "--seed", "0", "--eval-episodes", "5"]


def test_an_example_runs_as_a_script():
    stdout = _run_example(EXAMPLES["MazeA-v0"], EXAMPLE_ARGS)
    assert "MazeA-v0 (vds) after 300 steps" in stdout and "success rate" in stdout


FAST = [env_id for env_id in EXAMPLES if not env_id.startswith("Hand")]
HAND = [env_id for env_id in EXAMPLES if env_id.startswith("Hand")]


@pytest.mark.parametrize("env_id", FAST)
def test_example_runs(env_id, monkeypatch, capsys):
    stdout = _run_example_here(EXAMPLES[env_id], EXAMPLE_ARGS, monkeypatch, capsys)
    assert f"{env_id} (vds) after 300 steps" in stdout and "success rate" in stdout


@pytest.mark.slow
@pytest.mark.parametrize("env_id", HAND)
def test_hand_example_runs(env_id, monkeypatch, capsys):
    stdout = _run_example_here(EXAMPLES[env_id], EXAMPLE_ARGS, monkeypatch, capsys)
    assert f"{env_id} (vds) after 300 steps" in stdout and "success rate" in stdout


@pytest.mark.parametrize("curriculum", ["vds", "omega"])
def test_parking_example_runs(curriculum, monkeypatch, capsys):
    importlib.import_module("highway_env")  # pinned by the tests extra: never skipped
    path, args = OTHER_EXAMPLES["parking-v0"], ["--timesteps", "150", "--eval-episodes", "1", "--curriculum", curriculum]
    # VDS as a script (its own process), OMEGA in this one.
    stdout = _run_example(path, args) if curriculum == "vds" else _run_example_here(path, args, monkeypatch, capsys)
    assert f"parking-v0 ({curriculum}) after 150 steps" in stdout and "success rate" in stdout
