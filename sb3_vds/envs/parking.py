"""Candidate goals and goal setting for highway-env's ``parking-v0`` (``pip install 'sb3_vds[parking]'``), the env of
SB3's HER example.

``ParkingEnv`` draws an episode's goal among the parking spots no vehicle occupies (``_create_vehicles``: the middle of
a spot, heading along it, at rest) and keeps it as a ``Landmark`` in ``vehicle.goal``; observations show it through
the observation type's features, divided by its scales (``x, y, vx, vy, cos_h, sin_h`` over ``100, 100, 5, 5, 1, 1``
by default). :func:`parking_goals` draws candidates from that distribution, vectorised (highway-env 1.12.1),
:func:`set_parking_goal` moves the landmark, and :func:`parking_goal_map` turns an achieved goal (a pose with a
velocity) into one the landmark can represent: at rest, a unit heading. Nothing here imports highway_env.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np


def is_parking_env(env: gym.Env) -> bool:
    """Whether ``env`` (wrapped or not) is highway-env's ``ParkingEnv`` (or a subclass)."""
    return any(
        klass.__name__ == "ParkingEnv" and klass.__module__.startswith("highway_env.") for klass in type(env.unwrapped).__mro__
    )


def _vehicle(unwrapped: Any) -> Any:
    vehicles = getattr(unwrapped, "controlled_vehicles", None) or []
    if len(vehicles) != 1:
        raise ValueError(
            f"sb3_vds sets parking-v0's goal for one controlled vehicle, got config controlled_vehicles={len(vehicles)}: "
            "use the env's default config (controlled_vehicles=1)."
        )
    return vehicles[0]


def _features(unwrapped: Any) -> tuple[list[str], np.ndarray]:
    observation = unwrapped.observation_type
    features = list(observation.features)
    scales = np.broadcast_to(np.asarray(getattr(observation, "scales", 1.0), dtype=np.float64), (len(features),))
    return features, scales


def _goal_vector(unwrapped: Any, position: np.ndarray, heading: float) -> np.ndarray:
    """The observation's ``desired_goal`` for a goal landmark at ``position`` with ``heading``."""
    from_landmark = type(_vehicle(unwrapped).goal)(unwrapped.road, position, heading=heading)
    record = from_landmark.to_dict()
    features, scales = _features(unwrapped)
    return np.array([record[name] for name in features], dtype=np.float64) / scales


def parking_goals(env: Any, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` goals as ``ParkingEnv`` draws them: a free parking spot's middle, heading along the spot, at rest.

    :param env: the unwrapped ``ParkingEnv``, reset for the new episode
    :param n: number of candidates
    :param rng: the generator
    :return: goals ``(n, n_features)``
    """
    network = env.road.network
    occupied = {vehicle.lane_index for vehicle in env.road.vehicles}
    spots = [network.get_lane(index) for index in network.lanes_dict() if index not in occupied]
    if not spots:
        raise ValueError("parking-v0 has no free parking spot to draw a goal from: lower its config's vehicles_count.")
    goals = np.stack([_goal_vector(env, spot.position(spot.length / 2, 0), spot.heading) for spot in spots])
    return goals[rng.integers(len(spots), size=n)]


def set_parking_goal(env: Any, goal: np.ndarray) -> None:
    """Move the controlled vehicle's goal landmark to ``goal`` (position; heading if the features show it).

    :param env: the unwrapped ``ParkingEnv``
    :param goal: one goal ``(n_features,)`` in the observation's scale
    """
    landmark = _vehicle(env).goal
    features, scales = _features(env)
    values = dict(zip(features, np.asarray(goal, dtype=np.float64).reshape(-1) * scales, strict=True))
    if "x" not in values or "y" not in values:
        raise ValueError(f"sb3_vds sets parking-v0's goal by position: its observation features {features} lack x or y.")
    landmark.position = np.array([values["x"], values["y"]], dtype=np.float64)
    if "cos_h" in values and "sin_h" in values:
        landmark.heading = float(np.arctan2(values["sin_h"], values["cos_h"]))
    elif "heading" in values:
        landmark.heading = float(values["heading"])


def parking_goal_map(goals: np.ndarray, features: list[str]) -> np.ndarray:
    """Achieved goals as goals the landmark can be: zero velocity (and direction), a unit heading vector.

    :param goals: achieved goals ``(k, n_features)`` in the observation's scale
    :param features: the observation's feature names
    :return: the mapped goals ``(k, n_features)``
    """
    mapped = np.array(goals, dtype=np.float64, copy=True)
    for name in ("vx", "vy", "cos_d", "sin_d"):
        if name in features:
            mapped[:, features.index(name)] = 0.0
    if "presence" in features:
        mapped[:, features.index("presence")] = 1.0
    if "cos_h" in features and "sin_h" in features:
        cos, sin = features.index("cos_h"), features.index("sin_h")
        norm = np.hypot(mapped[:, cos], mapped[:, sin])
        safe = norm > 1e-12
        mapped[safe, cos] /= norm[safe]
        mapped[safe, sin] /= norm[safe]
        mapped[~safe, cos], mapped[~safe, sin] = 1.0, 0.0
    return mapped


def parking_features(env: gym.Env) -> list[str]:
    """The observation features of a ``ParkingEnv`` (wrapped or not), in the order of its goal vector."""
    return _features(env.unwrapped)[0]
