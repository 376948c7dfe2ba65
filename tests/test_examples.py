"""Every script in examples/ runs end to end (tiny budget) and prints its evaluation on uniform goals."""

import importlib
import os
import pathlib
import re
import subprocess
import sys

import pytest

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


def _run_example(env_id: str) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    command = [
        sys.executable,
        str({**EXAMPLES, **OTHER_EXAMPLES}[env_id]),
        "--timesteps",
        "300",
        "--seed",
        "0",
        "--eval-episodes",
        "5",
    ]
    result = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "success" in result.stdout
    assert env_id in result.stdout


FAST = [env_id for env_id in EXAMPLES if not env_id.startswith("Hand")]
HAND = [env_id for env_id in EXAMPLES if env_id.startswith("Hand")]


@pytest.mark.parametrize("env_id", FAST)
def test_example_runs(env_id):
    _run_example(env_id)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", HAND)
def test_hand_example_runs(env_id):
    _run_example(env_id)


@pytest.mark.parametrize("curriculum", ["vds", "omega"])
def test_parking_example_runs(curriculum):
    importlib.import_module("highway_env")  # pinned by the tests extra: never skipped
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    command = [sys.executable, str(OTHER_EXAMPLES["parking-v0"]), "--timesteps", "150", "--eval-episodes", "1"]
    result = subprocess.run([*command, "--curriculum", curriculum], cwd=ROOT, env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"parking-v0 ({curriculum}) after 150 steps" in result.stdout and "success rate" in result.stdout
