"""One name per configuration: method names built and parsed in one place; the layout of the library."""

import ast
import inspect
import json
import os
import subprocess
import sys

import pytest
from conftest import ROOT

from benchmarks.grids import GRIDS
from benchmarks.run_grid import result_dir, run_command
from sb3_vds import MEGACallback, VDSCallback
from sb3_vds.her.presets import ENSEMBLE_DEFAULTS, MEGA_DEFAULTS
from sb3_vds.tools.naming import (
    ENSEMBLE_OPTIONS,
    MEGA_OPTIONS,
    Method,
    format_method,
    her_twin,
    old_method_name,
    parse_method,
)

NAMES = [
    "ddpg",
    "ddpg+her",
    "ddpg+vds",
    "ddpg+her+vds",
    "ddpg+her[original-her]",
    "ddpg+her[sb3]",
    "td3+her+vds[sb3,n-candidates=32,hidden-sizes=8,batch-size=16]",
    "sac+her+vds[tau=0.01,paper-ensemble,updates-per-step=2]",
    "ddpg+her+vds[ensemble-size=5,disagreement=tanh]",
    "ddpg+her+vds[hidden-sizes=256x256x256,updates-per-step=1]",
    "ddpg+her+mega[n-candidates=50,bandwidth=0.2]",
    "sac+her+omega[step-reward=-0.5,clip-return=false]",
    "ddpg+her+omega[goal-filter=goal-box]",
    "sac+her+vds[clip-return=false]",
    "ddpg+her[clip-return=false]",
    "ddpg+her+vds[net-arch=64x64,n-candidates=32]",
    "sac+her[sb3-her-example,tau=0.01,net-arch=16,clip-return=false]",
]


@pytest.mark.parametrize("name", NAMES)
def test_names_parse_back_to_themselves(name):
    assert format_method(parse_method(name)) == name


def test_defaults_are_left_out_and_bad_names_refused():
    assert format_method(Method(tau=0.05, ensemble=(("ensemble_size", 3), ("hidden_sizes", [64, 64])), curriculum="vds")) == (
        "ddpg+her+vds"
    )
    assert her_twin("ddpg+her+vds[ensemble-size=5]") == "ddpg+her" and her_twin("ddpg+her") is None
    assert format_method(Method(curriculum="mega", mega=(("bandwidth", 0.1), ("n_candidates", 100)))) == "ddpg+her+mega"
    # The HER twin keeps what is not the curriculum's: the target clip.
    assert her_twin("sac+her+omega[step-reward=-0.5,clip-return=false]") == "sac+her[clip-return=false]"
    # The policy's sizes are the agent's: the twin keeps them; the configuration's own 3 x 256 is left out.
    assert her_twin("ddpg+her+vds[net-arch=64x64,ensemble-size=5]") == "ddpg+her[net-arch=64x64]"
    assert format_method(Method(net_arch=(256, 256, 256))) == "ddpg+her"
    assert parse_method("ddpg+her[net-arch=64x64]").cli_args() == [
        "--algo",
        "ddpg",
        "--curriculum",
        "uniform",
        "--net-arch",
        "64",
        "64",
    ]
    assert parse_method("ddpg+her+mega[n-candidates=50]").curriculum_kwargs() == {"n_candidates": 50}
    assert Method(curriculum="omega", mega=(("step_reward", -0.5),)).cli_args() == [
        *("--algo", "ddpg", "--curriculum", "omega", "--step-reward", "-0.5")
    ]
    assert parse_method("ddpg+her+mega[goal-filter=goal-box]").cli_args() == [
        *("--algo", "ddpg", "--curriculum", "mega", "--goal-filter", "goal-box")
    ]
    for bad, message in [
        ("ppo+her", "Unknown algorithm"),
        ("ddpg+her[ensemble-size=5]", "Only the vds curriculum"),
        ("ddpg+her+vds[q=5]", "unknown setting 'q=5'"),
        ("ddpg+her+vds+mega", "more than one curriculum"),
        ("ddpg+her+vds[bandwidth=0.2]", "unknown setting 'bandwidth=0.2'"),
        ("ddpg+her+mega[ensemble-size=5]", "Only the vds curriculum"),
        ("ddpg+her[clip-return=no]", "unknown setting 'clip-return=no'"),
        ("ddpg+her[net-arch=64xa]", "unknown setting 'net-arch=64xa'"),
        ("ddpg+her[net-arch=0]", "the policy's hidden sizes are positive integers"),
        ("DDPG", "not a method name"),
    ]:
        with pytest.raises(ValueError, match=message):
            parse_method(bad)


def test_labels_of_0_5_still_parse_with_a_warning():
    with pytest.warns(DeprecationWarning, match=r"the labels \['hidden', 'u'\] of sb3_vds 0.5 are deprecated"):
        method = parse_method("ddpg+her+vds[hidden=256x256x256,u=1]")
    assert format_method(method) == "ddpg+her+vds[hidden-sizes=256x256x256,updates-per-step=1]"
    with pytest.warns(DeprecationWarning, match="clip"):
        assert (
            format_method(parse_method("sac+her+omega[n=50,clip=false]")) == "sac+her+omega[n-candidates=50,clip-return=false]"
        )
    assert old_method_name("sac+her+omega[sb3,n-candidates=50,clip-return=false]") == "sac+her+omega[sb3,n=50,clip=false]"
    assert old_method_name("ddpg+her+vds[authors-maze-ensemble]") == "ddpg+her+vds[authors-maze-ensemble]"


def test_every_setting_is_spelled_as_its_argument():
    # The label is the callback's argument with dashes; the option too, VDS's ensemble's own with --ensemble-.
    for name, label, option in ENSEMBLE_OPTIONS + MEGA_OPTIONS:
        assert label == name.replace("_", "-") and option in (f"--{label}", f"--ensemble-{label}"), name


def test_ensemble_defaults_are_vds_callbacks():
    signature = inspect.signature(VDSCallback)
    defaults = {name: signature.parameters[name].default for name in ENSEMBLE_DEFAULTS if name != "n_candidates"}
    assert defaults == {name: value for name, value in ENSEMBLE_DEFAULTS.items() if name != "n_candidates"}


def test_mega_defaults_are_mega_callbacks():
    signature = inspect.signature(MEGACallback)
    assert {name: signature.parameters[name].default for name in MEGA_DEFAULTS} == MEGA_DEFAULTS


def test_every_committed_result_is_named_and_commanded_as_the_cli_names_it():
    checked = 0
    all_runs = [run for runs in GRIDS.values() for run in runs]
    for run in all_runs:
        path = os.path.join(result_dir(run), "summary.json")
        if not os.path.exists(path):
            continue
        with open(path) as file:
            summary = json.load(file)
        if summary["timesteps"] < run.timesteps:
            continue  # a grid whose budget the shared run has not reached yet (hand-paper)
        assert summary["method"] == run.method == format_method(parse_method(summary["method"]))
        command = " ".join(["python", *run_command(run)[1:]]).replace(ROOT + os.sep, "")
        commands = [summary["command"].replace(" --torch-threads 2", "")]
        commands += [earlier["command"] for earlier in summary.get("earlier_commands", [])]
        if command not in commands and summary["timesteps"] > run.timesteps:
            # A grid that reads the first part of a longer run (curricula-fetchpush's 700k of main-fetchpush's 1M):
            # the run was trained by the grid that defines its whole budget.
            longer = [other for other in all_runs if other.key == run.key and other.timesteps == summary["timesteps"]]
            command = " ".join(["python", *run_command(longer[0])[1:]]).replace(ROOT + os.sep, "") if longer else command
        # A run trained before 0.6 was commanded in 0.5's spelling: its directory and options as 0.5 named them.
        spelled_0_5 = command.replace(run.method, old_method_name(run.method))
        for new, old in (
            ("--ensemble-hidden-sizes ", "--ensemble-hidden "),
            ("--ensemble-batch-size ", "--ensemble-batch "),
            ("--ensemble-actor-precision ", "--actor-precision "),
        ):
            spelled_0_5 = spelled_0_5.replace(new, old)
        assert command in commands or spelled_0_5 in commands, run.key
        checked += 1
    assert checked >= 130  # runs shared by several grids count once per grid


def _imports(path):
    tree = ast.parse(open(path).read())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
        elif isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)


def test_library_never_imports_the_tooling():
    package = os.path.join(ROOT, "sb3_vds")
    for root, _, files in os.walk(package):
        relative = os.path.relpath(root, package)
        if relative.split(os.sep)[0] in ("tools", "zoo"):
            continue
        for name in files:
            # train.py and plot.py at the top are the CLIs' entry points (python -m sb3_vds.train).
            if name.endswith(".py") and not (relative == "." and name in ("train.py", "plot.py")):
                path = os.path.join(root, name)
                assert not any(module.startswith("sb3_vds.tools") for module in _imports(path)), path


def test_import_prints_nothing():
    result = subprocess.run([sys.executable, "-c", "import sb3_vds"], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0 and result.stdout == "" and result.stderr == ""


def test_old_names_and_module_paths_still_work_with_a_warning():
    import sb3_vds
    from sb3_vds.curricula.selectors import GoalSelector
    from sb3_vds.curricula.vds import callback
    from sb3_vds.her.presets import PAPER_ENSEMBLE_KWARGS

    with pytest.warns(DeprecationWarning, match=r"sb3_vds.GoalSelector is deprecated .*sb3_vds.curricula.selectors"):
        assert sb3_vds.GoalSelector is GoalSelector
    with pytest.warns(DeprecationWarning, match="sb3_vds.her.presets"):
        assert sb3_vds.PAPER_ENSEMBLE_KWARGS is PAPER_ENSEMBLE_KWARGS
    # An old module path is the new module itself (pickles that name it still load), with a warning.
    code = (
        "import warnings; warnings.simplefilter('always')\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    import sb3_vds.callback as old\n"
        "    import sb3_vds.curricula.vds.callback as new\n"
        "print(old is new, [str(w.message) for w in caught if w.category is DeprecationWarning])"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.stdout.startswith("True ['sb3_vds: the module sb3_vds.callback moved to sb3_vds.curricula.vds.callback")
    assert callback.VDSCallback is sb3_vds.VDSCallback
    with pytest.raises(AttributeError, match="has no attribute 'GoalSampler'"):
        sb3_vds.GoalSampler  # noqa: B018  (removed in 0.6, as announced)
