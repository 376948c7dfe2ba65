"""A run's random streams: what ``Model.load`` re-seeds, kept so that a resumed run continues them.

SB3's ``load`` calls ``set_random_seed`` with the model's seed, which re-seeds numpy's and torch's global
generators, the action space and (at their next reset) the envs: a resumed run would draw its starts,
exploration noise and relabelling again from where the run began.
"""

from __future__ import annotations

import json
from typing import IO, Any

import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.common.data_files import from_json_data, load_legacy_pickle, to_json_data
from sb3_vds.curricula.wrapper import find_curriculum


def _env_streams(venv: VecEnv) -> list[dict[str, Any]]:
    return [generator.bit_generator.state for generator in venv.get_attr("np_random")]


def get_random_state(model: BaseAlgorithm, eval_env: VecEnv | None = None) -> dict[str, Any]:
    """Every random stream a run draws from, as it stands now.

    numpy's and torch's global generators (SB3's HER relabelling, the exploration noise), the action
    space's, the curriculum's, and the ``np_random`` of each training and evaluation env (starts, object
    placements, evaluation goals).

    :param model: the model, with its ``VecGoalCurriculum`` env
    :param eval_env: the evaluation vec env, if any
    :return: a picklable state for :func:`set_random_state`
    """
    env = model.get_env()
    assert env is not None
    return {
        "numpy": np.random.get_state(),  # noqa: NPY002  (SB3 draws from numpy's legacy global generator)
        "torch": th.get_rng_state(),
        "torch_cuda": th.cuda.get_rng_state_all() if th.cuda.is_available() else [],
        "action_space": model.action_space.np_random.bit_generator.state,
        "curriculum": find_curriculum(env, "get_random_state").get_curriculum_state(),
        "train_envs": _env_streams(env),
        "eval_envs": [] if eval_env is None else _env_streams(eval_env),
    }


def set_random_state(model: BaseAlgorithm, eval_env: VecEnv | None, state: dict[str, Any]) -> None:
    """Put :func:`get_random_state`'s streams back, after ``Model.load`` (which re-seeded them).

    The resumed run still is not bit-identical to an uninterrupted one: its first ``learn`` resets the envs,
    so the episodes that had just begun at the save begin anew.

    :param model: the loaded model, with its ``VecGoalCurriculum`` env
    :param eval_env: the evaluation vec env, not yet reset (None if the state holds none)
    :param state: :func:`get_random_state`'s output
    """
    env = model.get_env()
    assert env is not None
    streams = [(env, "train_envs"), *([] if eval_env is None else [(eval_env, "eval_envs")])]
    for venv, key in streams:
        if len(state[key]) != venv.num_envs:
            raise ValueError(
                f"The checkpoint's random state holds {len(state[key])} {key.replace('_', ' ')}, this run has "
                f"{venv.num_envs}: resume with the checkpoint's numbers of envs (the CLI's --n-envs and --eval-envs)."
            )
    np.random.set_state(state["numpy"])  # noqa: NPY002
    th.set_rng_state(state["torch"])
    if state["torch_cuda"] and th.cuda.is_available():
        th.cuda.set_rng_state_all(state["torch_cuda"])
    model.action_space.np_random.bit_generator.state = state["action_space"]
    find_curriculum(env, "set_random_state").set_curriculum_state(state["curriculum"])
    for venv, key in streams:
        # The seeds SB3 left for the next reset would re-seed these streams from the start.
        venv.unwrapped._reset_seeds()
        for index, env_state in enumerate(state[key]):
            generator = np.random.Generator(getattr(np.random, env_state["bit_generator"])())
            generator.bit_generator.state = env_state
            venv.set_attr("np_random", generator, indices=[index])


def dump_random_state(state: dict[str, Any], file: IO[str]) -> None:
    """Write :func:`get_random_state`'s output to an open text file as JSON (data only, see
    :mod:`sb3_vds.common.data_files`).

    :param state: the streams
    :param file: the file, opened for writing text
    """
    json.dump(to_json_data(state), file)


def read_random_state(path: str) -> dict[str, Any]:
    """The streams :func:`dump_random_state` wrote to ``path``; a ``.pkl`` of sb3_vds < 0.6 is read through an
    allow-list of data types, so that a crafted file cannot run code.

    :param path: the file
    :return: the state for :func:`set_random_state`
    """
    if path.endswith(".pkl"):
        with open(path, "rb") as binary:
            state: dict[str, Any] = load_legacy_pickle(binary)
            return state
    with open(path) as file:
        return dict(from_json_data(json.load(file)))
