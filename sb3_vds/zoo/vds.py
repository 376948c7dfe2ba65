"""``--conf-file sb3_vds.zoo.vds``: the zoo configuration of :mod:`sb3_vds.zoo` with VDS (as ``sb3_vds.zoo``)."""

from __future__ import annotations

from typing import Any

from sb3_vds.zoo import conf_hyperparams


def __getattr__(name: str) -> Any:
    return conf_hyperparams(__name__, name, "vds")
