"""Every command and Python snippet of the README and the documentation runs (tiny budgets); git keeps results,
not run dirs."""

import os
import re
import shutil
import subprocess

import pytest
from conftest import ROOT, TINY_CLI, TINY_ENSEMBLE, TINY_POLICY, TINY_ZOO, run_as_main


def _blocks(language, page="README.md"):
    with open(os.path.join(ROOT, page)) as file:
        text = file.read()
    return re.findall(rf"```{language}\n(.*?)```", text, flags=re.S)


def _readme_blocks(language):
    return _blocks(language)


#: The documentation's pages (Markdown), relative to the repository.
DOC_PAGES = sorted(
    os.path.relpath(os.path.join(root, name), ROOT)
    for root, _, names in os.walk(os.path.join(ROOT, "docs"))
    if "_build" not in root
    for name in names
    if name.endswith(".md")
)


#: How the README's commands are shortened for the tests (argparse keeps the last value of a repeated option).
README_TINY = {
    "-m sb3_vds.train": ["--timesteps", "200", "--eval-freq", "200", *TINY_CLI, *TINY_POLICY],
    "-m sb3_vds.plot": [],
    "examples/": ["--timesteps", "300", "--eval-episodes", "5"],
    "-m rl_zoo3.train": ["-n", "300", "--eval-freq", "200", "--eval-episodes", "2", "--num-threads", "1", *TINY_ZOO],
    "-m rl_zoo3.enjoy": [],
    "-m benchmarks.run_grid": ["--list"],
    "-m benchmarks.cost": ["--timesteps", "200", "--repeats", "1", "--output", "cost.csv"],
}


def _commands(page):
    return [line for block in _blocks("bash", page) for line in block.splitlines() if line.startswith("python ")]


def test_the_readme_and_the_docs_show_commands():
    assert len([command for page in ["README.md", *DOC_PAGES] for command in _commands(page)]) >= 10


@pytest.mark.parametrize("page", [page for page in ["README.md", *DOC_PAGES] if _commands(page)])
def test_readme_and_docs_commands_run(page, tmp_path, monkeypatch, capsys):
    # Page by page (a page's commands may use what its earlier ones wrote), so that pages run in parallel.
    from sb3_vds.curricula import registry

    commands = _commands(page)
    monkeypatch.chdir(tmp_path)  # each command's runs/, plots/ and logs/ land there
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # what a command registers stays in it
    for command in commands:
        words = command.split("#")[0].split()[1:]
        kind = next(key for key in README_TINY if " ".join(words).startswith(key))
        if kind.startswith("examples/"):
            words[0] = os.path.join(ROOT, words[0])
        if kind == "-m benchmarks.cost":
            words = [w for w in words if w != "FetchPush-v4"]  # one env is enough to exercise the command
        tiny = README_TINY[kind]
        if kind == "-m sb3_vds.train" and not {"uniform", "mega", "omega", "achieved"} & set(words):
            tiny = [*tiny, "--heatmap-freq", "200", *TINY_ENSEMBLE]  # small ensembles (a uniform run has none)
        # The same command with a tiny budget.
        status, output = run_as_main([*words, *tiny], monkeypatch, capsys)
        assert status == 0, (command, output.out[-1000:], output.err[-2000:])
    if page == os.path.join("docs", "guide", "cli.md"):
        assert (tmp_path / "plots" / "mazeb.png").exists()
        assert list((tmp_path / "plots" / "mazec_heatmaps").glob("*.png"))


def test_readme_python_snippets_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for block in _readme_blocks("python"):
        # Same code, tiny budgets: training lengths become 300 steps, candidates 32.
        code = re.sub(r"learn\((\d[\d_]*)", "learn(300", block)
        code = code.replace("n_candidates=1000", "n_candidates=32")
        exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["model"].num_timesteps > 0


@pytest.mark.parametrize("page", [page for page in DOC_PAGES if _blocks("python", page)])
def test_docs_python_snippets_run(page, tmp_path, monkeypatch):
    from sb3_vds.curricula import registry

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))  # a page's registrations stay in it
    namespace: dict = {"__name__": "__main__"}
    for block in _blocks("python", page):
        code = re.sub(r"learn\((\d[\d_]*)", "learn(300", block).replace("n_candidates=1000", "n_candidates=32")
        exec(compile(code, page, "exec"), namespace)
    assert "env" in namespace
    assert "model" not in namespace or namespace["model"].num_timesteps > 0


@pytest.mark.parametrize("env_id, steps", [("PointMaze_UMaze-v3", 700), ("AntMaze_UMaze-v5", 1500)])
def test_quickstart_as_written_trains_on_long_episodes(env_id, steps, tmp_path, monkeypatch):
    # learning_starts=100 ends before PointMaze's 300-step (AntMaze's 700-step) episodes: VDSCallback raises
    # it to one episode per env, with a warning, and HER trains past it instead of failing to sample.
    monkeypatch.chdir(tmp_path)
    quickstart = _readme_blocks("python")[0]
    assert '"MazeB-v0"' in quickstart and "learning_starts=100" in quickstart
    code = re.sub(r"learn\((\d[\d_]*)", f"learn({steps}", quickstart).replace('"MazeB-v0"', repr(env_id))
    namespace: dict = {}
    with pytest.warns(UserWarning, match=r"learning_starts=100 starts training at step 102, before the first episodes end"):
        exec(compile(code.replace("n_candidates=1000", "n_candidates=32"), "README.md", "exec"), namespace)
    model = namespace["model"]
    limit = model.get_env().get_attr("spec")[0].max_episode_steps
    assert model.learning_starts == 2 * limit < steps == model.num_timesteps
    assert model._n_updates > 0


def test_git_keeps_result_files_and_ignores_run_directories():
    # A worktree's .git is a file: any .git makes a checkout.
    if shutil.which("git") is None or not os.path.exists(os.path.join(ROOT, ".git")):
        pytest.skip("not a git checkout")

    def ignored(path):
        return subprocess.run(["git", "check-ignore", "-q", path], cwd=ROOT, check=False).returncode == 0

    # The committed evidence: every finished run's files and the grids' CSVs.
    assert not ignored("benchmarks/results/runs/MazeB-v0/ddpg+her/s0/summary.json")
    assert not ignored("benchmarks/results/main-mazes.csv")
    # Checkpoints, TensorBoard files and users' own runs stay out.
    assert ignored("benchmarks/runs/MazeB-v0/ddpg+her/s0/checkpoint/model.zip")
    assert ignored("runs/demo/evaluations.csv")
