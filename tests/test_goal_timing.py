"""Goals and evaluations come after the training of the cycle before them (issue: goals one cycle late).

MazeA, 2 envs, the default configuration: a rollout is one 50-step episode per env (100 env steps), then 40
policy updates (from the rollout that ends past learning_starts = 100) and 20 ensemble updates (0.5 per step).
"""

import pytest
from stable_baselines3 import DDPG
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_vds import VDSCallback, VecGoalCurriculum
from sb3_vds.curricula.vds.curriculum import VDSCurriculum
from sb3_vds.curricula.wrapper import find_curriculum
from sb3_vds.her.presets import her_kwargs
from sb3_vds.tools import eval_checkpoint
from sb3_vds.tools.run_dir import RunDirectory


def _model_and_callbacks(tmp_path, normalize=False):
    env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0))
    kwargs = her_kwargs("ddpg", env=env)
    if normalize:  # rewards only: SB3 then acts on VecNormalize's copy of the curriculum's observation
        env = VecNormalize(env, norm_obs=False, norm_reward=True)
    kwargs["policy_kwargs"]["net_arch"] = [16]
    model = DDPG(env=env, seed=0, **kwargs)
    vds = VDSCallback(ensemble_size=2, hidden_sizes=(8,), batch_size=16, n_candidates=16)
    evaluations = eval_checkpoint.EvalCheckpointCallback(
        run_dir=RunDirectory(str(tmp_path)),
        eval_env=make_vec_env("MazeA-v0", n_envs=1, seed=1),
        eval_freq=100,
        n_eval_episodes=1,
        checkpoint_freq=0,
        curriculum_callback=vds,
        verbose=0,
    )
    return model, vds, evaluations


def test_each_goal_and_evaluation_sees_the_training_before_it(tmp_path, monkeypatch):
    model, vds, evaluations = _model_and_callbacks(tmp_path)
    choices, evals = [], []
    select, evaluate = VDSCurriculum.select, eval_checkpoint.evaluate_success

    def spy_select(self, choice, candidates, rng):
        choices.append((model.num_timesteps, model._n_updates, vds.n_ensemble_updates, len(candidates)))
        return select(self, choice, candidates, rng)

    def spy_evaluate(model_, env, n_episodes):
        evals.append((model_.num_timesteps, model_._n_updates))
        return evaluate(model_, env, n_episodes)

    monkeypatch.setattr(VDSCurriculum, "select", spy_select)
    monkeypatch.setattr(eval_checkpoint, "evaluate_success", spy_evaluate)
    model.learn(400, callback=[vds, evaluations])
    # Episodes begun at steps 100, 200, 300 (both envs at once) got goals chosen after that rollout's training;
    # at 400 learn() ends and the goals wait (pending) for the next rollout. Before the fix, the choice at 200
    # had seen 0 policy and 0 ensemble updates, the one at 300 40 and 20.
    assert choices == [(100, 0, 0, 2), (200, 40, 20, 2), (300, 80, 40, 2)]
    # Each evaluation row is the policy after its cycle's training; the last one is the final model.
    assert evals == [(100, 0), (200, 40), (300, 80), (400, 120)]
    assert model._n_updates == 120


@pytest.mark.parametrize("normalize", [False, True], ids=["plain", "vec-normalize"])
def test_the_curriculum_writes_the_chosen_goal_into_the_observation_the_policy_acts_on(tmp_path, monkeypatch, normalize):
    model, vds, evaluations = _model_and_callbacks(tmp_path, normalize)
    acted = []
    predict = model.predict

    def spy_predict(observation, *args, **kwargs):
        if len(observation["desired_goal"]) == 2:  # the training envs (the evaluation env has one)
            acted.append(observation["desired_goal"].copy())
        return predict(observation, *args, **kwargs)

    monkeypatch.setattr(model, "predict", spy_predict)
    model.learn(300, callback=[vds, evaluations])
    chosen = find_curriculum(model.get_env()).chosen_goals
    # 2 first goals, then 2 per episode start at steps 100 and 200 (those of 300 are pending). SB3 acts at
    # random before learning_starts (100 steps: 50 vec steps), then asks the policy at every vec step: the
    # goals chosen at 100 and 200 after training are the ones it acted on at those episodes' first steps.
    assert len(chosen) == 6 and len(acted) == 100
    assert (acted[0] == chosen[2:4]).all() and (acted[50] == chosen[4:6]).all()
    assert all((acted[i] == chosen[2:4]).all() for i in range(50))
