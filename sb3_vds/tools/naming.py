"""Method names: one function builds a run's method name, one parses it.

A method name spells what a run trains: the algorithm, ``+her`` with hindsight relabelling, ``+<curriculum>``
for a curriculum other than uniform goals, and in brackets every setting that differs from the defaults::

    ddpg+her                        DDPG+HER, the default configuration, uniform goals (plain HER)
    ddpg+her+vds                    the same agent with the VDS curriculum and its default ensemble
    ddpg+her[original-her]          the original HER's exact settings (its slow target schedule)
    ddpg+her[net-arch=64x64]        the policy's hidden sizes 64, 64 instead of the configuration's 3 x 256
    ddpg+her+vds[ensemble-size=5,disagreement=tanh]     VDS with 5 members and f = tanh
    sac+her+vds[paper-ensemble,updates-per-step=2]      the paper's ensemble, updated twice per policy step
    sac+her+omega[step-reward=-0.5,clip-return=false]   OMEGA on dense rewards (its cutoff in their scale), no clip

A setting is spelled as its callback's argument with dashes (``updates_per_step`` -> ``updates-per-step=``), and on
the command line so too, VDS's ensemble settings with the prefix ``--ensemble-`` (``--ensemble-updates-per-step``:
the command line sets the policy too). The short labels of sb3_vds 0.5 (``k``, ``u``, ``f``, ...) are still read,
with a ``DeprecationWarning``, until 0.7.

The CLI (``python -m sb3_vds.train``), the benchmark grids, their runner and their report all name runs
through :func:`format_method` and read names through :func:`parse_method`, so that a name means one
configuration everywhere. A setting equal to its default is left out of the name.
"""

from __future__ import annotations

import dataclasses
import re
import warnings
from typing import Any

from sb3_vds.curricula.registry import curriculum_names
from sb3_vds.her.presets import (
    ALGORITHMS,
    CONFIGS,
    ENSEMBLE_DEFAULTS,
    ENSEMBLE_PRESETS,
    MEGA_DEFAULTS,
    NET_ARCH,
    config_tau,
)


def _label(name: str) -> str:
    return name.replace("_", "-")


#: The ensemble's own settings, which the command line spells with ``--ensemble-`` before their label.
_ENSEMBLE_OWN = (
    "hidden_sizes",
    "batch_size",
    "updates_per_step",
    "target_update",
    "init",
    "normalizer",
    "actor_precision",
    "member_precision",
)
#: VDS's ensemble settings as ``(VDSCallback argument, label in a method name, CLI option)``: the label is the
#: argument with dashes, the option too (with ``--ensemble-`` for the ensemble's own).
ENSEMBLE_OPTIONS: tuple[tuple[str, str, str], ...] = tuple(
    (name, _label(name), f"--{'ensemble-' if name in _ENSEMBLE_OWN else ''}{_label(name)}")
    for name in ("ensemble_size", "n_candidates", "disagreement", *_ENSEMBLE_OWN)
)
_LABEL_TO_OPTION = {label: name for name, label, _ in ENSEMBLE_OPTIONS}
#: MEGA/OMEGA's settings as ``(MEGACallback argument, label in a method name, CLI option)``; N is spelled as VDS's.
MEGA_OPTIONS: tuple[tuple[str, str, str], ...] = tuple(
    (name, _label(name), f"--{_label(name)}")
    for name in (
        "n_candidates",
        "bandwidth",
        "density_samples",
        "refit_every",
        "omega_refit_every",
        "step_reward",
        "goal_filter",
    )
)
_MEGA_LABEL_TO_OPTION = {label: name for name, label, _ in MEGA_OPTIONS}
#: The labels of sb3_vds 0.5 (and of 0.6's first runs), read as the new ones with a warning until 0.7.
OLD_LABELS: dict[str, str] = {
    "k": "ensemble-size",
    "n": "n-candidates",
    "f": "disagreement",
    "hidden": "hidden-sizes",
    "batch": "batch-size",
    "u": "updates-per-step",
    "targets": "target-update",
    "norm": "normalizer",
    "actor": "actor-precision",
    "density": "density-samples",
    "refit": "refit-every",
    "omega-refit": "omega-refit-every",
    "filter": "goal-filter",
    "clip": "clip-return",
}
#: The curricula whose settings :data:`MEGA_OPTIONS` are.
MEGA_CURRICULA = ("mega", "omega")
_NAME_PATTERN = re.compile(r"(?P<parts>[a-z0-9]+(?:\+[a-z0-9]+)*)(?:\[(?P<variant>[^\[\]]*)\])?")


@dataclasses.dataclass(frozen=True)
class Method:
    """What a run trains, as its method name spells it.

    :param algo: ``"ddpg"``, ``"td3"``, ``"sac"`` or ``"tqc"``
    :param her: hindsight relabelling (``HerReplayBuffer``)
    :param curriculum: how training goals are chosen (``"uniform"``: the env's own distribution, plain HER)
    :param config: the agent's configuration, a name of :data:`sb3_vds.her.presets.CONFIGS`
    :param tau: the Polyak coefficient when it differs from the configuration's, else None
    :param net_arch: the policy's hidden sizes (actor and critics) when they differ from the configuration's
        (:data:`sb3_vds.her.presets.NET_ARCH`), else None
    :param ensemble_preset: the ensemble's preset, a name of :data:`sb3_vds.her.presets.ENSEMBLE_PRESETS`
    :param ensemble: ensemble settings that differ from the preset, as sorted ``(VDSCallback argument, value)``
    :param mega: MEGA/OMEGA's settings that differ from ``MEGACallback``'s defaults, as sorted ``(argument, value)``
    :param clip_return: TD targets clipped to the sparse rewards' return range, the policy's and the ensemble's
        (``clip-return=false`` in a name, ``--clip-return false``: dense rewards)
    """

    algo: str = "ddpg"
    her: bool = True
    curriculum: str = "uniform"
    config: str = "default"
    tau: float | None = None
    net_arch: tuple[int, ...] | None = None
    ensemble_preset: str = "default"
    ensemble: tuple[tuple[str, Any], ...] = ()
    clip_return: bool = True
    mega: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.algo not in ALGORITHMS:
            raise ValueError(f"Unknown algorithm {self.algo!r} in a method: use one of {list(ALGORITHMS)}.")
        if self.curriculum not in curriculum_names():
            raise ValueError(
                f"Unknown curriculum {self.curriculum!r} in a method: use one of {list(curriculum_names())} "
                "(sb3_vds.curricula.registry.register_curriculum adds one)."
            )
        if self.config not in CONFIGS:
            raise ValueError(f"Unknown configuration {self.config!r} in a method: use one of {list(CONFIGS)}.")
        if self.ensemble_preset not in ENSEMBLE_PRESETS:
            raise ValueError(f"Unknown ensemble preset {self.ensemble_preset!r}: use one of {list(ENSEMBLE_PRESETS)}.")
        if self.curriculum != "vds" and (self.ensemble or self.ensemble_preset != "default"):
            raise ValueError("Only the vds curriculum has an ensemble to set: drop the ensemble settings or use vds.")
        defaults = {**ENSEMBLE_DEFAULTS, **ENSEMBLE_PRESETS[self.ensemble_preset]}
        # Canonical form: settings equal to their default dropped, the rest sorted, sequences as tuples.
        ensemble = {name: tuple(value) if isinstance(value, (list, tuple)) else value for name, value in self.ensemble}
        unknown = sorted(set(ensemble) - set(ENSEMBLE_DEFAULTS))
        if unknown:
            raise ValueError(f"Unknown ensemble settings {unknown}: use {sorted(ENSEMBLE_DEFAULTS)}.")
        kept = tuple(sorted((name, value) for name, value in ensemble.items() if value != defaults[name]))
        object.__setattr__(self, "ensemble", kept)
        if self.mega and self.curriculum not in MEGA_CURRICULA:
            raise ValueError(f"Only the mega and omega curricula have MEGA's settings, this method's is {self.curriculum}.")
        mega = dict(self.mega)
        unknown = sorted(set(mega) - set(MEGA_DEFAULTS))
        if unknown:
            raise ValueError(f"Unknown MEGA settings {unknown}: use {sorted(MEGA_DEFAULTS)}.")
        mega_kept = tuple(sorted((name, value) for name, value in mega.items() if value != MEGA_DEFAULTS[name]))
        object.__setattr__(self, "mega", mega_kept)
        if self.tau is not None and float(self.tau) == config_tau(self.config, self.algo):
            object.__setattr__(self, "tau", None)
        if self.net_arch is not None:
            net_arch = tuple(self.net_arch)
            if not net_arch or not all(isinstance(size, int) and size > 0 for size in net_arch):
                raise ValueError(
                    f"net_arch {self.net_arch!r}: the policy's hidden sizes are positive integers, e.g. (64, 64)."
                )
            object.__setattr__(self, "net_arch", None if net_arch == NET_ARCH else net_arch)

    @property
    def vds(self) -> bool:
        """Whether the run uses the VDS curriculum."""
        return self.curriculum == "vds"

    def ensemble_kwargs(self) -> dict[str, Any]:
        """``VDSCallback`` arguments of this method: the preset's, then the method's own settings."""
        return {**ENSEMBLE_PRESETS[self.ensemble_preset], **dict(self.ensemble), **self.clip_kwargs()}

    def curriculum_kwargs(self) -> dict[str, Any]:
        """The arguments of this method's curriculum callback: VDS's ensemble settings, MEGA's settings, else none."""
        if self.vds:
            return self.ensemble_kwargs()
        return dict(self.mega)

    def clip_kwargs(self) -> dict[str, Any]:
        """``clip_return=False`` where this method does not clip (the callback's and ``her_kwargs``' argument)."""
        return {} if self.clip_return else {"clip_return": False}

    def cli_args(self) -> list[str]:
        """The ``python -m sb3_vds.train`` options that train this method (the defaults left out)."""
        args = ["--algo", self.algo, "--curriculum", self.curriculum]
        args += [] if self.her else ["--no-her"]
        args += [] if self.config == "default" else ["--config", self.config]
        args += [] if self.tau is None else ["--tau", _label_value(self.tau)]
        args += [] if self.net_arch is None else ["--net-arch", *map(str, self.net_arch)]
        args += [] if self.ensemble_preset == "default" else ["--ensemble-preset", self.ensemble_preset]
        values = dict(self.ensemble)
        for name, _, option in ENSEMBLE_OPTIONS:
            if name in values:
                value = values[name]
                args += [option, *map(str, value)] if isinstance(value, tuple) else [option, _label_value(value)]
        mega = dict(self.mega)
        args += [item for name, _, option in MEGA_OPTIONS if name in mega for item in (option, _label_value(mega[name]))]
        args += [] if self.clip_return else ["--clip-return", "false"]
        return args


def _label_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "x".join(str(item) for item in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def format_method(method: Method) -> str:
    """The method's name, e.g. ``ddpg+her+vds[ensemble-size=5,disagreement=tanh]`` (the inverse of :func:`parse_method`).

    :param method: the method
    :return: its name
    """
    parts = [method.algo] + (["her"] if method.her else []) + ([] if method.curriculum == "uniform" else [method.curriculum])
    variant = [] if method.config == "default" else [method.config]
    variant += [] if method.tau is None else [f"tau={_label_value(method.tau)}"]
    variant += [] if method.net_arch is None else [f"net-arch={_label_value(method.net_arch)}"]
    variant += [] if method.ensemble_preset == "default" else [f"{method.ensemble_preset}-ensemble"]
    values = dict(method.ensemble)
    variant += [f"{label}={_label_value(values[name])}" for name, label, _ in ENSEMBLE_OPTIONS if name in values]
    mega = dict(method.mega)
    variant += [f"{label}={_label_value(mega[name])}" for name, label, _ in MEGA_OPTIONS if name in mega]
    variant += [] if method.clip_return else ["clip-return=false"]
    name = "+".join(parts)
    return f"{name}[{','.join(variant)}]" if variant else name


def old_method_name(name: str) -> str:
    """The name sb3_vds 0.5 gave the method ``name`` names (its short labels: ``[u=1]`` for ``[updates-per-step=1]``),
    to find a run directory it named.

    :param name: a method name as :func:`format_method` writes it
    :return: the same name in 0.5's labels
    """
    head, bracket, variant = name.partition("[")
    if not bracket:
        return name
    new_to_old = {new: old for old, new in OLD_LABELS.items()}
    items = []
    for item in variant.rstrip("]").split(","):
        label, equals, value = item.partition("=")
        items.append(f"{new_to_old.get(label, label)}={value}" if equals else item)
    return f"{head}[{','.join(items)}]"


def _parse_value(name: str, text: str, defaults: dict[str, Any] = ENSEMBLE_DEFAULTS) -> Any:
    default = defaults[name]
    if default is None:
        return float(text)
    if isinstance(default, bool):
        if text not in ("true", "false"):
            raise ValueError(text)
        return text == "true"
    if isinstance(default, tuple):
        return tuple(int(item) for item in text.split("x"))
    if isinstance(default, str):
        return text
    return type(default)(float(text)) if isinstance(default, float) else int(text)


def parse_method(name: str) -> Method:
    """The :class:`Method` a name spells (the inverse of :func:`format_method`).

    :param name: a method name, e.g. ``sac+her+vds[updates-per-step=1]`` (0.5's labels, ``[u=1]``, with a warning)
    :return: the method
    """
    match = _NAME_PATTERN.fullmatch(name)
    if match is None:
        raise ValueError(
            f"{name!r} is not a method name: write <algo>[+her][+<curriculum>][settings], e.g. ddpg+her+vds[ensemble-size=5]."
        )
    algo, *rest = match.group("parts").split("+")
    her = bool(rest) and rest[0] == "her"
    rest = rest[1:] if her else rest
    if len(rest) > 1:
        raise ValueError(f"{name!r} names more than one curriculum ({rest}): a run has one.")
    fields: dict[str, Any] = {"algo": algo, "her": her, "curriculum": rest[0] if rest else "uniform"}
    ensemble: list[tuple[str, Any]] = []
    mega: list[tuple[str, Any]] = []
    old = []
    for item in filter(None, (match.group("variant") or "").split(",")):
        label, _, value = item.partition("=")
        if label in OLD_LABELS and value:
            old.append(label)
            label = OLD_LABELS[label]
        try:
            if item in CONFIGS:
                fields["config"] = item
            elif item.endswith("-ensemble") and item[: -len("-ensemble")] in ENSEMBLE_PRESETS:
                fields["ensemble_preset"] = item[: -len("-ensemble")]
            elif label == "tau" and value:
                fields["tau"] = float(value)
            elif label == "net-arch" and value:
                fields["net_arch"] = tuple(int(size) for size in value.split("x"))
            elif label == "clip-return" and value in ("true", "false"):
                fields["clip_return"] = value == "true"
            elif fields["curriculum"] in MEGA_CURRICULA and label in _MEGA_LABEL_TO_OPTION and value:
                setting = _MEGA_LABEL_TO_OPTION[label]
                mega.append((setting, _parse_value(setting, value, MEGA_DEFAULTS)))
            elif label in _LABEL_TO_OPTION and value:
                ensemble.append((_LABEL_TO_OPTION[label], _parse_value(_LABEL_TO_OPTION[label], value)))
            else:
                raise ValueError
        except ValueError:
            raise ValueError(
                f"{name!r}: unknown setting {item!r} in brackets: use a configuration ({', '.join(CONFIGS[1:])}), "
                f"tau=<value>, net-arch=<sizes, e.g. 64x64>, clip-return=false, <preset>-ensemble or one of "
                f"{[label for _, label, _ in ENSEMBLE_OPTIONS]}=<value> "
                f"(mega, omega: {[label for _, label, _ in MEGA_OPTIONS]}=<value>)."
            ) from None
    if old:
        warnings.warn(
            f"{name!r}: the labels {old} of sb3_vds 0.5 are deprecated (read until 0.7): write "
            f"{[OLD_LABELS[label] for label in old]}, as format_method does.",
            DeprecationWarning,
            stacklevel=2,
        )
    return Method(ensemble=tuple(ensemble), mega=tuple(mega), **fields)


def method_algo(name: str) -> str:
    """The algorithm of a method name (``sac`` for ``sac+her+vds``).

    :param name: a method name
    :return: its algorithm
    """
    return parse_method(name).algo


def her_twin(name: str) -> str | None:
    """The name of the same method with uniform goals (plain HER), or None if ``name`` has no curriculum.

    :param name: a method name
    :return: the twin's name
    """
    method = parse_method(name)
    if method.curriculum == "uniform":
        return None
    return format_method(dataclasses.replace(method, curriculum="uniform", ensemble_preset="default", ensemble=(), mega=()))
