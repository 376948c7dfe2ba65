"""The curriculum callbacks' saved state: an entry of the model's zip, read back with one-line errors."""

from __future__ import annotations

import os
import pickle
import zipfile
from typing import Any

from stable_baselines3.common.vec_env import VecEnv

from sb3_vds.common.data_files import load_tensors

#: Name of the curriculum's entry in the model's zip (not ``.pth``: SB3's ``load`` matches those exactly).
STATE_ENTRY = "vds_curriculum.pt"

#: The keys every saved VDS state holds (``"env"``, the env it was saved with, is absent from 0.4.1's).
STATE_KEYS = ("config", "ensemble", "optimizer", "rng_state", "curriculum", "n_ensemble_updates", "update_budget")

#: Settings that fix the shapes of the saved ensemble: ``VDSCallback.load`` cannot override them.
ARCHITECTURE_KEYS = ("ensemble_size", "hidden_sizes")


def env_signature(venv: VecEnv) -> dict[str, Any]:
    """What a saved VDS state must match: the env's id (None for envs made without ``gym.make``), the number
    of envs and the spaces.

    :param venv: the model's env
    :return: ``{"env_id", "n_envs", "observation_space", "action_space"}``
    """
    try:
        spec = venv.get_attr("spec", indices=[0])[0]
    except AttributeError:
        spec = None
    return {
        "env_id": getattr(spec, "id", None),
        "n_envs": venv.num_envs,
        "observation_space": str(venv.observation_space),
        "action_space": str(venv.action_space),
    }


def short_error(error: BaseException, last_line: bool = False) -> str:
    """The first sentence of an error's first (or last) line, at most 160 characters."""
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()] or [type(error).__name__]
    text = (lines[-1] if last_line else lines[0]).split(". ")[0]
    return text if len(text) <= 160 else text[:157] + "..."


def read_state(
    path: str,
    entry: str = STATE_ENTRY,
    keys: tuple[str, ...] = STATE_KEYS,
    config_keys: tuple[str, ...] = ARCHITECTURE_KEYS,
    name: str = "VDS",
    writer: str = "VDSCallback",
) -> dict[str, Any]:
    """The curriculum state stored in the model's zip at ``path``, or a one-line error naming the file and the fix.

    :param path: the model's zip
    :param entry: the state's entry in the zip (:data:`STATE_ENTRY` for VDS)
    :param keys: the keys every such state holds
    :param config_keys: the keys its ``"config"`` must hold
    :param name: how messages name the state (``"VDS"``, ``"MEGA"``)
    :param writer: the callback class whose ``save`` writes it
    :return: the state
    """
    handle = f"{writer[: -len('Callback')].lower()}_callback" if writer.endswith("Callback") else writer
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path} does not exist: pass the file written by model.save(path) and {handle}.save(path).")
    try:
        with zipfile.ZipFile(path) as archive:
            if entry not in archive.namelist():
                raise ValueError(f"{path} holds no {name} state: it was saved without {handle}.save(path).")
            data = archive.read(entry)
    except (zipfile.BadZipFile, EOFError, OSError) as error:
        raise ValueError(
            f"{path} is not a readable model zip ({error}): it is truncated or corrupt; save it again "
            f"(model.save(path), then {handle}.save(path)) or use an earlier checkpoint."
        ) from error
    try:
        # Data only (tensors, numbers, strings, containers; numpy arrays from sb3_vds < 0.6): never runs code.
        state = load_tensors(data)
    except pickle.UnpicklingError as error:
        raise ValueError(
            f"{path}: its {name} state {entry} holds more than data ({short_error(error)}): it was not written by "
            f"{writer}.save, and is not loaded, because reading it could run code."
        ) from error
    except (RuntimeError, EOFError, ValueError, TypeError, AttributeError) as error:
        detail = short_error(error)
        raise ValueError(
            f"{path}: its {name} state {entry} is truncated or corrupt ({detail}): save it again with "
            f"{handle}.save(path) or use an earlier checkpoint."
        ) from error
    missing = [key for key in keys if key not in state] if isinstance(state, dict) else list(keys)
    if missing or not isinstance(state.get("config"), dict) or any(key not in state["config"] for key in config_keys):
        raise ValueError(
            f"{path}: its {name} state {entry} lacks {missing or ['config']}: it was not written by "
            f"{writer}.save; save it again with {handle}.save(path)."
        )
    return state


def zip_path(path: str | os.PathLike[str]) -> str:
    path = os.fspath(path)
    return path if path.endswith(".zip") else path + ".zip"
