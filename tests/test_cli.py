"""The training CLI: train, evaluate, checkpoint, resume, refuse to lose or mix runs, name methods."""

import importlib
import itertools
import json
import os
import pickle

import numpy as np
import pytest
from conftest import TINY_CLI, TINY_ENSEMBLE, TINY_NETS, TINY_POLICY, TINY_VARIANT, read_rows

from sb3_vds import __version__, plot, train
from sb3_vds.common.data_files import from_json_data, to_json_data
from sb3_vds.common.evaluation import evaluate_success
from sb3_vds.tools import experiment, logger, machine, run_dir
from sb3_vds.tools.eval_checkpoint import EvalCheckpointCallback
from sb3_vds.tools.naming import format_method, parse_method


def test_cli_trains_evaluates_checkpoints_and_resumes(tmp_path):
    log_dir = str(tmp_path / "run")
    args = ["--env", "MazeA-v0", "--timesteps", "400", "--eval-freq", "200", "--log-dir", log_dir, "--buffer-size", "400"]
    args += [*TINY_CLI, *TINY_NETS]
    assert train.main(args) == 0
    rows = read_rows(os.path.join(log_dir, "evaluations.csv"))
    assert [int(row["timesteps"]) for row in rows] == [200, 400]
    assert set(rows[0]) == set(run_dir.EVAL_FIELDS)
    assert all(0 <= float(row["success_rate"]) <= 1 for row in rows)
    assert os.path.exists(os.path.join(log_dir, "checkpoint", "model.zip"))
    assert os.path.exists(os.path.join(log_dir, "checkpoint", "replay_buffer.pkl"))
    with open(os.path.join(log_dir, "summary.json")) as file:
        summary = json.load(file)
    assert summary["method"] == f"ddpg+her+vds[{TINY_VARIANT}]" and summary["timesteps"] == 400
    assert summary["curriculum_update_seconds"] > 0 and summary["counters_since_timesteps"] == 0
    assert summary["sb3_vds_version"] == __version__
    assert summary["cpu"] == machine.cpu_model() != ""
    goals = np.load(os.path.join(log_dir, "checkpoint", run_dir.CHOSEN_GOALS_FILE))
    # 2 envs: a first reset each, then one per 50-step episode; the goals chosen at the last step took no step: not counted.
    assert goals.shape == (2 + 2 * (400 // 2 // 50 - 1), 2)
    # Resume continues from the checkpoint's step count and curriculum, and its summary covers the whole run.
    # The budget and the buffer grow together: the checkpoint's 400-transition buffer must not wrap.
    # And the checkpoint is found even as a killed process's swap left it: moved aside, its successor unwritten.
    os.rename(os.path.join(log_dir, "checkpoint"), os.path.join(log_dir, "checkpoint.old"))
    assert run_dir.RunDirectory(log_dir).read_checkpoint_meta()["timesteps"] == 400
    # A checkpoint of sb3_vds <= 0.5.2 names the curriculum's training seconds "vds_update_seconds": still counted.
    meta_path = os.path.join(log_dir, "checkpoint.old", run_dir.META_FILE)
    with open(meta_path) as file:
        meta = json.load(file)
    meta["counters"]["vds_update_seconds"] = meta["counters"].pop("curriculum_update_seconds")
    with open(meta_path, "w") as file:
        json.dump(meta, file)
    assert train.main([*args[:2], "--timesteps", "600", *args[4:], "--resume", "--buffer-size", "600"]) == 0
    with open(os.path.join(log_dir, "checkpoint", "replay_buffer.pkl"), "rb") as file:
        buffer = pickle.load(file)
    assert buffer.buffer_size == 300  # per env (2 envs), and now exactly full again: pos 0, nothing overwritten
    rows = read_rows(os.path.join(log_dir, "evaluations.csv"))
    assert [int(row["timesteps"]) for row in rows] == [200, 400, 600]
    assert float(rows[2]["wall_seconds"]) > float(rows[1]["wall_seconds"])
    with open(os.path.join(log_dir, "summary.json")) as file:
        resumed = json.load(file)
    assert resumed["timesteps"] == 600 and resumed["counters_since_timesteps"] == 0
    for key in ("eval_seconds", "curriculum_update_seconds", "curriculum_scoring_seconds", "curriculum_candidates_seconds"):
        assert resumed[key] > summary[key], key
    resumed_goals = np.load(os.path.join(log_dir, "checkpoint", run_dir.CHOSEN_GOALS_FILE))
    # The resumed process resets both envs (2 new goals) and runs 100 more steps in each (2 episode ends each, the
    # goals chosen at the last one not counted).
    assert resumed_goals.shape == (len(goals) + 2 + 2 * (200 // 2 // 50 - 1), 2)
    np.testing.assert_array_equal(resumed_goals[: len(goals)], goals)


def test_summaries_of_older_versions_are_read_under_the_current_names(tmp_path):
    directory = run_dir.RunDirectory(str(tmp_path))
    old = {"method": "ddpg+her+mega", "env": "MazeB-v0", "seed": 0, "timesteps": 100, "wall_seconds": 9.0}
    old.update({"eval_seconds": 1.0, "vds_update_seconds": 2.5, "curriculum_candidates_seconds": 0.1})
    old.update({"curriculum_scoring_seconds": 0.2, "curriculum_set_goal_seconds": 0.3})
    with open(directory.file(run_dir.SUMMARY_FILE), "w") as file:
        json.dump(old, file)
    summary = directory.read_summary()
    assert summary["curriculum_update_seconds"] == 2.5 and "vds_update_seconds" not in summary
    with open(directory.file(run_dir.SUMMARY_FILE), "w") as file:
        json.dump({**old, "curriculum_update_seconds": 2.5}, file)
    with pytest.raises(ValueError, match="both 'vds_update_seconds' and 'curriculum_update_seconds'"):
        directory.read_summary()


def test_random_state_survives_the_reseeding_of_load():
    import torch as th
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_vds import VecGoalCurriculum
    from sb3_vds.common.evaluation import evaluate_success
    from sb3_vds.common.random_state import get_random_state, set_random_state

    env = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0), n_candidates=8)
    eval_env = make_vec_env("MazeA-v0", n_envs=2, seed=10_000)
    model = DDPG(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs=dict(net_arch=[8]),
        learning_starts=100,
        batch_size=16,
        buffer_size=1_000,
        train_freq=(50, "step"),
        gradient_steps=1,
        seed=0,
    )
    model.learn(200)
    evaluate_success(model, eval_env, 2)

    def draws():
        train_obs, eval_obs = env.reset(), eval_env.reset()
        return {
            "numpy": np.random.random_sample(),  # noqa: NPY002  (the global generator SB3 draws from)
            "torch": th.rand(1).numpy(),
            "action space": model.action_space.sample(),
            # MazeA's start is fixed and the curriculum sets the goals: draw from the envs' own generators too.
            "train envs": [generator.random() for generator in env.get_attr("np_random")],
            "eval envs": [generator.random() for generator in eval_env.get_attr("np_random")],
            **{f"train {key}": value for key, value in train_obs.items()},
            **{f"eval {key}": value for key, value in eval_obs.items()},
        }

    # Through the checkpoint's JSON, as a resume reads it.
    state = from_json_data(json.loads(json.dumps(to_json_data(get_random_state(model, eval_env)))))
    expected = draws()

    def reseed():  # what Model.load and a fresh evaluation env do
        model.set_random_seed(0)
        eval_env.seed(10_000)

    reseed()
    restarted = draws()
    reseed()
    set_random_state(model, eval_env, state)
    restored = draws()
    for name, value in expected.items():
        np.testing.assert_array_equal(restored[name], value, err_msg=name)
    # Without the restore, the reseeded streams give other goals (those of the run's first reset).
    for name in ("train desired_goal", "eval desired_goal"):
        assert not np.array_equal(restarted[name], expected[name]), name
    state["train_envs"] = state["train_envs"][:1]
    with pytest.raises(ValueError, match="--n-envs"):
        set_random_state(model, eval_env, state)


def test_summary_names_every_cpu_that_trained_the_run(tmp_path, monkeypatch):
    """Wall-clock compares only on one CPU model: a run resumed on another names both, and each process's part."""
    log_dir = str(tmp_path / "run")
    args = ["--env", "MazeA-v0", "--curriculum", "uniform", "--timesteps", "200", "--eval-freq", "200", "--log-dir", log_dir]

    def train_on(cpu, timesteps, *extra):
        monkeypatch.setattr(experiment, "cpu_model", lambda: cpu)
        args[args.index("--timesteps") + 1] = str(timesteps)
        assert train.main([*args, *TINY_CLI, *TINY_POLICY, *extra]) == 0
        with open(os.path.join(log_dir, "summary.json")) as file:
            return json.load(file)

    whole = train_on("CPU A", 200)
    assert whole["cpu"] == "CPU A" and "segments" not in whole
    resumed = train_on("CPU B", 300, "--resume")
    assert resumed["cpu"] == "CPU A + CPU B"
    assert resumed["segments"] == [
        {"from_timesteps": 0, "sb3_vds_version": __version__, "cpu": "CPU A"},
        {"from_timesteps": 200, "sb3_vds_version": __version__, "cpu": "CPU B"},
    ]
    # A process that trains nothing (the budget reached) adds no part.
    assert train_on("CPU C", 300, "--resume")["cpu"] == "CPU A + CPU B"
    # A checkpoint of an sb3_vds that did not record the parts: the steps before it went on an unknown CPU.
    meta_path = os.path.join(log_dir, "checkpoint", run_dir.META_FILE)
    with open(meta_path) as file:
        meta = json.load(file)
    del meta["segments"]
    with open(meta_path, "w") as file:
        json.dump(meta, file)
    older = train_on("CPU A", 400, "--resume")
    assert older["cpu"] == "unrecorded + CPU A"
    later = {"from_timesteps": 300, "sb3_vds_version": __version__, "cpu": "CPU A"}
    assert older["segments"] == [{"from_timesteps": 0}, later]
    # Damaged parts are refused, naming the file.
    meta["segments"] = [{"cpu": "CPU A"}]
    with pytest.raises(ValueError, match=r"meta\.json: its 'segments'"):
        run_dir.check_checkpoint_meta(meta, meta_path)


def test_resumed_run_continues_sb3s_progress_log(tmp_path):
    """SB3 opens progress.csv with "w+": a resume must keep the rows its checkpoint covers, and only those."""
    path = str(tmp_path / run_dir.PROGRESS_FILE)
    with open(path, "w") as file:
        # The third row is a dump that recorded no step: it stays with the rows before it.
        file.write("time/total_timesteps,rollout/success_rate\n100,0.1\n200,0.2\n,0.25\n300,0.3\n,0.35\n")
    log = logger.make_logger(str(tmp_path), ["csv"], resumed_at=200)
    log.record("time/total_timesteps", 300)
    log.record("rollout/success_rate", 0.5)
    log.record("train/actor_loss", -1.5)  # a key the earlier part never logged
    log.dump(300)
    log.close()
    rows = read_rows(path)
    assert [row["time/total_timesteps"] for row in rows] == ["100", "200", "", "300"]
    assert [row["rollout/success_rate"] for row in rows] == ["0.1", "0.2", "0.25", "0.5"]
    assert [row["train/actor_loss"] for row in rows] == ["", "", "", "-1.5"]
    # A new run starts the log afresh, as SB3 does; so does a resume whose log is missing.
    logger.make_logger(str(tmp_path), ["csv"]).close()
    assert read_rows(path) == []
    logger.make_logger(str(tmp_path / "other"), ["csv"], resumed_at=200).close()
    assert os.path.getsize(str(tmp_path / "other" / run_dir.PROGRESS_FILE)) == 0


def test_resumed_uniform_run_does_not_replay_its_goals(tmp_path):
    log_dir = str(tmp_path / "run")
    args = ["--env", "MazeA-v0", "--curriculum", "uniform", "--timesteps", "200", "--eval-freq", "200", "--log-dir", log_dir]
    assert train.main([*args, *TINY_CLI, *TINY_POLICY]) == 0
    assert os.path.exists(os.path.join(log_dir, "checkpoint", run_dir.RANDOM_STATE_FILE))
    goals = np.load(os.path.join(log_dir, "checkpoint", run_dir.CHOSEN_GOALS_FILE))
    with open(os.path.join(log_dir, "checkpoint", run_dir.RANDOM_STATE_FILE)) as file:
        state = from_json_data(json.load(file))
    args[args.index("--timesteps") + 1] = "300"
    assert train.main([*args, *TINY_CLI, *TINY_POLICY, "--resume"]) == 0
    resumed = np.load(os.path.join(log_dir, "checkpoint", run_dir.CHOSEN_GOALS_FILE))
    # The resumed process's first reset chooses 2 goals: from the checkpoint's stream, not the seed's again. Its 50
    # steps per env end one episode each, at the last step: those goals took no step and are not counted.
    assert len(resumed) == len(goals) + 2
    assert not np.array_equal(resumed[len(goals) : len(goals) + 2], goals[:2])
    # Exactly the goals that the checkpoint's curriculum stream draws next.
    from stable_baselines3.common.env_util import make_vec_env

    from sb3_vds import VecGoalCurriculum

    # The run's N (the wrapper's default) and its generator's state.
    fresh = VecGoalCurriculum(make_vec_env("MazeA-v0", n_envs=2, seed=0), n_candidates=state["curriculum"]["n_candidates"])
    fresh.set_curriculum_state(state["curriculum"])
    np.testing.assert_array_equal(fresh.reset()["desired_goal"], resumed[len(goals) : len(goals) + 2].astype(np.float32))


def test_cli_refuses_to_lose_or_mix_runs(tmp_path, capsys):
    log_dir = str(tmp_path / "run")
    args = ["--env", "MazeA-v0", "--curriculum", "uniform", "--timesteps", "100", "--eval-freq", "100", "--log-dir", log_dir]
    args += [*TINY_CLI, *TINY_POLICY]

    def refused(extra, message):
        with pytest.raises(SystemExit):
            train.main([*args, *extra])
        assert message in capsys.readouterr().err, message

    assert train.main(args) == 0
    before = read_rows(os.path.join(log_dir, "evaluations.csv"))
    # A second new run in the same directory would delete the first one's results.
    refused([], "already holds a run: pass --resume to continue it, --overwrite to replace it")
    assert read_rows(os.path.join(log_dir, "evaluations.csv")) == before
    # A resume with options the checkpoint was not trained with would train another method on its results.
    refused(["--resume", "--curriculum", "vds"], "--curriculum vds differs from the checkpoint")
    refused(["--resume", "--algo", "td3"], "trained with --algo ddpg: pass that to continue the run")
    refused(["--resume", "--seed", "1"], "--seed 1 differs")
    refused(["--resume", "--tau", "0.01"], "trained with no --tau")
    refused(["--resume", "--net-arch", "32"], "--net-arch 32 differs from the checkpoint")
    refused(["--resume", "--no-her"], "--no-her differs from the checkpoint")
    # Options that would be ignored, and values that cannot work.
    refused(["--ensemble-size", "5", "--overwrite"], "--ensemble-size: only --curriculum vds has an ensemble to set")
    refused(["--resume", "--overwrite"], "pass one of them")
    refused(["--eval-freq", "0"], "must be a positive integer")
    refused(["--tau", "1.5"], "must be in (0, 1]")
    # Options left out keep the checkpoint's; --overwrite starts the run again.
    assert train.main([*args, "--resume", "--timesteps", "200"]) == 0
    assert len(read_rows(os.path.join(log_dir, "evaluations.csv"))) == 2
    # TensorBoard's event files go too (TensorBoard would show the old run's curves beside the new one's).
    open(os.path.join(log_dir, "events.out.tfevents.1.host.1.0"), "wb").close()
    assert train.main([*args, "--overwrite"]) == 0
    assert len(read_rows(os.path.join(log_dir, "evaluations.csv"))) == 1
    assert not [name for name in os.listdir(log_dir) if name.startswith("events.out.tfevents.")]


def test_method_names_spell_the_variant():
    def name(*argv):
        args = train.build_parser().parse_args(list(argv))
        train.complete_args(args, None)
        return format_method(train.method_from_args(args))

    assert name() == "ddpg+her+vds"
    assert name("--curriculum", "uniform", "--config", "sb3") == "ddpg+her[sb3]"
    assert name("--curriculum", "uniform", "--config", "original-her") == "ddpg+her[original-her]"
    assert name("--disagreement", "tanh", "--ensemble-size", "5") == "ddpg+her+vds[ensemble-size=5,disagreement=tanh]"
    assert name("--algo", "sac", "--tau", "0.01", "--ensemble-preset", "paper") == "sac+her+vds[tau=0.01,paper-ensemble]"
    assert name("--curriculum", "uniform", "--net-arch", "64", "64") == "ddpg+her[net-arch=64x64]"
    assert name("--net-arch", "256", "256", "256") == "ddpg+her+vds"
    # A setting equal to its default names the same configuration, so the same method.
    assert name("--tau", "0.05", "--ensemble-hidden-sizes", "64", "64", "--ensemble-updates-per-step", "0.5") == "ddpg+her+vds"
    assert (
        name("--ensemble-hidden-sizes", "32", "--ensemble-updates-per-step", "1")
        == "ddpg+her+vds[hidden-sizes=32,updates-per-step=1]"
    )
    # The options of 0.5 that 0.6 renamed still work, with a warning, and name the same method.
    with pytest.warns(DeprecationWarning) as caught:
        old = name("--ensemble-hidden", "32", "--ensemble-batch", "64", "--actor-precision", "float32")
    assert old == name("--ensemble-hidden-sizes", "32", "--ensemble-batch-size", "64", "--ensemble-actor-precision", "float32")
    assert [str(w.message) for w in caught] == [
        "--ensemble-hidden is deprecated (removed in 0.7): use --ensemble-hidden-sizes",
        "--ensemble-batch is deprecated (removed in 0.7): use --ensemble-batch-size",
        "--actor-precision is deprecated (removed in 0.7): use --ensemble-actor-precision",
    ]
    # The run.json of a 0.5 run names them as 0.5 did: read under the new names.
    recorded = train.check_recorded_options({"ensemble_hidden": [32], "actor_precision": "float32"}, "run.json")
    assert recorded == {"ensemble_hidden_sizes": [32], "ensemble_actor_precision": "float32"}
    # The spellings of 0.4, deprecated in 0.5, are gone in 0.6.
    for old in (["--sampler", "uniform"], ["--vds-preset", "paper"], ["--config", "paper"]):
        with pytest.raises(SystemExit):
            name(*old)


def test_recover_checkpoint_prefers_the_finished_swap(tmp_path):
    directory = run_dir.RunDirectory(str(tmp_path))
    os.makedirs(tmp_path / "checkpoint.old")
    (tmp_path / "checkpoint.old" / "meta.json").write_text(json.dumps({"timesteps": 100, "files": {}}))
    os.makedirs(tmp_path / "checkpoint.tmp")
    (tmp_path / "checkpoint.tmp" / "model.zip").write_text("12345")
    assert directory.read_checkpoint_meta()["timesteps"] == 100  # a .tmp without meta.json is half-written
    (tmp_path / "checkpoint.tmp" / "meta.json").write_text("")  # killed while meta.json was still empty
    assert directory.read_checkpoint_meta()["timesteps"] == 100
    # meta.json lists a file that is not there, or not whole: not complete either.
    (tmp_path / "checkpoint.tmp" / "meta.json").write_text(json.dumps({"timesteps": 200, "files": {"model.zip": 6}}))
    assert directory.read_checkpoint_meta()["timesteps"] == 100
    (tmp_path / "checkpoint.tmp" / "meta.json").write_text(json.dumps({"timesteps": 200, "files": {"model.zip": 5}}))
    assert directory.read_checkpoint_meta()["timesteps"] == 200
    directory.recover_checkpoint()
    assert sorted(os.listdir(tmp_path)) == ["checkpoint"]
    assert sorted(os.listdir(tmp_path / "checkpoint")) == ["meta.json", "model.zip"]
    assert directory.read_checkpoint_meta()["timesteps"] == 200
    os.remove(tmp_path / "checkpoint" / "model.zip")
    assert directory.read_checkpoint_meta() is None
    assert "model.zip is missing" in directory.damaged_checkpoint()


def test_mid_run_checkpoint_holds_whole_episodes(tmp_path):
    from stable_baselines3 import DDPG

    from sb3_vds.her.presets import her_original_kwargs

    env = experiment.make_train_env("MazeA-v0", 2, 0, "dummy")
    eval_env = experiment.make_vec_env("MazeA-v0", n_envs=2, seed=1)
    kwargs = her_original_kwargs("ddpg", 50)
    kwargs.update(buffer_size=1000, gradient_steps=1)
    kwargs["policy_kwargs"]["net_arch"] = [8]
    model = DDPG(env=env, seed=0, **kwargs)
    callback = EvalCheckpointCallback(
        run_dir=run_dir.RunDirectory(str(tmp_path)),
        eval_env=eval_env,
        eval_freq=10_000,
        n_eval_episodes=2,
        checkpoint_freq=200,
    )
    # The checkpoint at 200 steps is the last one written (learn() alone writes no final one).
    model.learn(300, callback=callback)
    with open(tmp_path / "checkpoint" / "replay_buffer.pkl", "rb") as file:
        buffer = pickle.load(file)
    with open(tmp_path / "checkpoint" / "meta.json") as file:
        assert json.load(file)["timesteps"] == 200
    # 100 transitions per env: both envs' second episode is stored whole, its last step included.
    assert buffer.pos == 100
    np.testing.assert_array_equal(buffer.ep_length[:100], 50)
    np.testing.assert_array_equal(buffer.ep_start[50:100], 50)
    # And after the gradient steps of the cycle that ended there (one per 100-step cycle from 100 steps on).
    assert DDPG.load(tmp_path / "checkpoint" / "model.zip", env=env)._n_updates == 2


@pytest.mark.parametrize(
    "extra, method",
    [
        (["--curriculum", "uniform", "--no-her"], "ddpg"),
        (["--algo", "sac", "--vec-env", "subproc", *TINY_NETS], f"sac+her+vds[{TINY_VARIANT}]"),
        (["--config", "sb3", "--algo", "td3", "--heatmap-freq", "200", *TINY_NETS], f"td3+her+vds[sb3,{TINY_VARIANT}]"),
        (["--curriculum", "omega", "--heatmap-freq", "200"], "ddpg+her+omega"),
        (["--curriculum", "uniform", "--heatmap-freq", "200"], "ddpg+her"),
    ],
)
def test_cli_variants(tmp_path, extra, method):
    log_dir = str(tmp_path / "run")
    args = [
        "--env",
        "MazeC-v0",
        "--timesteps",
        "200",
        "--eval-freq",
        "200",
        "--log-dir",
        log_dir,
        *TINY_CLI,
        *extra,
    ]
    assert train.main(args) == 0
    with open(os.path.join(log_dir, "summary.json")) as file:
        assert json.load(file)["method"] == method
    with open(os.path.join(log_dir, "checkpoint", "meta.json")) as file:
        # --n-envs defaults to the paper's: a single env for SAC (Appendix D), 2 for DDPG/TD3.
        assert json.load(file)["config"]["n_envs"] == (1 if method.startswith("sac") else 2)
    row = read_rows(os.path.join(log_dir, "evaluations.csv"))[0]
    assert 0 <= float(row["success_rate_all"]) <= 1
    if "--heatmap-freq" in extra:
        # Each curriculum's maps (VDS: the frontier figure; MEGA/OMEGA: density, Q, cutoff; HER: the critic's Q),
        # which the plot renders.
        with np.load(os.path.join(log_dir, "heatmaps", "step_200.npz")) as data:
            maps = set(data.files) - {"step", "free"}
        expected = {"vds": {"p", "q_mean", "delta"}, "omega": {"log_density", "q", "eligible"}, "uniform": {"q"}}
        assert maps == expected[parse_method(method).curriculum]
        assert [os.path.basename(name) for name in plot.render_heatmaps([log_dir], str(tmp_path / "out.png"))] == [
            "run_step_200.png"
        ]


def test_n_envs_defaults_to_the_papers_or_the_checkpoints():
    def n_envs(argv, saved=None):
        args = train.build_parser().parse_args(argv)
        train.complete_args(args, saved)
        return args.n_envs

    assert n_envs(["--algo", "sac"]) == 1
    assert n_envs(["--algo", "td3"]) == 2
    # Resuming a SAC run that was started with 2 envs keeps 2 (its replay buffer is laid out per env).
    assert n_envs(["--algo", "sac"], {"algo": "sac", "n_envs": 2}) == 2
    with pytest.raises(train.UsageError, match="--n-envs 3 differs from the checkpoint"):
        n_envs(["--algo", "sac", "--n-envs", "3"], {"algo": "sac", "n_envs": 2})


def test_each_seed_evaluates_on_episodes_of_its_own():
    # make_vec_env seeds env i with seed + i: eval envs seeded seed + 10000 gave seeds 0 and 1 nine of ten eval
    # envs' episodes in common. MazeA's goals are continuous, so a goal two seeds share is a shared stream.
    def first_goals(seed, n_envs=10):
        env = experiment.make_eval_env("MazeA-v0", n_envs, seed)
        goals = [env.reset()["desired_goal"] for _ in range(3)]
        env.close()
        return np.concatenate(goals)

    goals = {seed: first_goals(seed) for seed in range(5)}
    np.testing.assert_array_equal(first_goals(0), goals[0])  # the same seed evaluates on the same episodes
    for first, second in itertools.combinations(goals, 2):
        shared = {tuple(goal) for goal in goals[first]} & {tuple(goal) for goal in goals[second]}
        assert not shared, (first, second, len(shared))
    assert experiment.eval_seed(3, 10) == experiment.EVAL_SEEDS_FROM + 30


def test_evaluation_counts_reachable_goals_only():
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env

    class StayAtStart:
        def predict(self, obs, deterministic=True):
            return np.zeros((len(obs["observation"]), 2), dtype=np.float32), None

    class SucceedsWhereReachable(gym.Wrapper):
        """Reports success at an episode's end exactly where its goal is reachable."""

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            if terminated or truncated:
                info = {**info, "is_success": float(self.env.unwrapped.is_reachable(obs["desired_goal"]))}
            return obs, reward, terminated, truncated, info

    env = make_vec_env("MazeC-v0", n_envs=4, seed=0)
    # Staying at the start succeeds only for goals within 0.1 of it, all reachable.
    assert evaluate_success(StayAtStart(), env, 400)["mean_return"] <= -49
    # Success exactly on the reachable goals: the reachable episodes' rate is 1, all episodes' is the reachable
    # share (72 of MazeC's 97 free cells; 400 episodes: within 3 standard deviations, 0.07).
    env = make_vec_env("MazeC-v0", n_envs=4, seed=0, wrapper_class=SucceedsWhereReachable)
    result = evaluate_success(StayAtStart(), env, 400)
    assert result["success_rate"] == 1.0
    assert result["success_rate_all"] == pytest.approx(72 / 97, abs=0.07)
    # Without a reachability check (every goal reachable) the two rates agree.
    fully = make_vec_env("MazeA-v0", n_envs=2, seed=0, wrapper_class=SucceedsWhereReachable)
    both = evaluate_success(StayAtStart(), fully, 20)
    assert both["success_rate"] == both["success_rate_all"] == 1.0


def test_resume_in_the_default_directory_keeps_the_checkpoints_n_envs(tmp_path, monkeypatch):
    # The default --log-dir is named from the defaults; a resume there must still take --n-envs from the checkpoint.
    monkeypatch.chdir(tmp_path)
    args = ["--env", "MazeA-v0", "--algo", "sac", "--curriculum", "uniform", "--eval-freq", "100", *TINY_CLI, *TINY_POLICY]
    assert train.main([*args, "--timesteps", "100", "--n-envs", "2"]) == 0
    assert train.main([*args, "--timesteps", "200", "--resume"]) == 0
    with open(tmp_path / "runs" / "MazeA-v0_sac+her[net-arch=16]_s0" / "checkpoint" / "meta.json") as file:
        meta = json.load(file)
    assert meta["timesteps"] == 200 and meta["config"]["n_envs"] == 2


def test_resume_keeps_the_runs_evaluation_schedule_unless_told_otherwise(tmp_path):
    log_dir = str(tmp_path / "run")
    args = ["--env", "MazeA-v0", "--curriculum", "uniform", "--log-dir", log_dir, *TINY_CLI, *TINY_POLICY]
    assert train.main([*args, "--timesteps", "200", "--eval-freq", "100"]) == 0
    # Left out on resume: the run's --eval-freq 100 (MazeA's default would be 5000), so rows at 300 and 400.
    assert train.main([*args, "--timesteps", "400", "--resume"]) == 0
    # Given: the new schedule.
    assert train.main([*args, "--timesteps", "600", "--resume", "--eval-freq", "200"]) == 0
    rows = [int(row["timesteps"]) for row in read_rows(os.path.join(log_dir, "evaluations.csv"))]
    assert rows == [100, 200, 300, 400, 600]


@pytest.mark.parametrize(
    "env_id, steps, packages",
    [("PointMaze_UMaze-v3", 1200, []), ("PandaReach-v3", 200, ["--gym-packages", "panda_gym"])],
)
def test_cli_trains_goal_envs_sb3_vds_does_not_ship(env_id, steps, packages, tmp_path, capsys, recwarn):
    if packages:
        importlib.import_module(packages[-1])  # pinned by the tests extra: never skipped
    log_dir = str(tmp_path / "run")
    args = ["--env", env_id, *packages, "--timesteps", str(steps), "--eval-freq", str(steps), "--log-dir", log_dir]
    assert train.main([*args, *TINY_CLI, *TINY_NETS, "--verbose", "1"]) == 0
    out = capsys.readouterr().out
    limit = {"PointMaze_UMaze-v3": 300, "PandaReach-v3": 50}[env_id]
    assert f"{env_id}: T = {limit} (its spec's time limit)" in out
    summary = run_dir.RunDirectory(log_dir).read_summary()
    assert summary["timesteps"] == steps and summary["curriculum_update_seconds"] > 0
    assert [int(row["timesteps"]) for row in read_rows(os.path.join(log_dir, "evaluations.csv"))] == [steps]
    # panda-gym's envs are wrapped in SeededResets (training and evaluation), so nothing warns of its reseeding.
    assert not [w for w in recwarn if "reseed from OS entropy" in str(w.message)]


def test_resume_finds_a_default_directory_that_0_5_named(tmp_path, monkeypatch, capsys):
    # Without --log-dir a run lives in runs/<env>_<method>_s<seed>; 0.5 spelled the method with its short labels.
    monkeypatch.chdir(tmp_path)
    # (0.5 had no --net-arch: the run's policy is the configuration's.)
    args = ["--env", "MazeA-v0", "--timesteps", "200", "--eval-freq", "100", "--ensemble-updates-per-step", "1"]
    args += [*TINY_CLI, *TINY_ENSEMBLE]
    old = os.path.join("runs", "MazeA-v0_ddpg+her+vds[n=32,hidden=8,batch=16,u=1]_s0")
    assert train.main([*args, "--log-dir", old]) == 0
    assert train.main([*args[:3], "300", *args[4:], "--resume"]) == 0
    assert f"resuming {old}, named by sb3_vds 0.5" in capsys.readouterr().err
    assert [int(row["timesteps"]) for row in read_rows(os.path.join(old, "evaluations.csv"))] == [100, 200, 300]
    assert os.listdir("runs") == [os.path.basename(old)]
