"""Hyperparameters by environment, from the paper's Appendix B, the named presets, and the algorithm registry.

Where Appendix B is silent (learning rates, batch sizes, replay size, updates per step), the
defaults of each config dataclass hold: SAC's published values (Haarnoja et al., 2018).

A run's hyperparameters resolve in layers: the algorithm's defaults, the environment's Appendix B entry
(sizes, latent sizes, beta schedules), the named preset, then the run's own overrides. The ``default``
preset adds nothing: LILAC's defaults are the configuration the project recommends
(docs/algorithms.md). ``paper`` turns off the switches the recommended LILAC turns on, reproducing
Appendix B and Algorithm 1 as the paper reads.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from lilac.agents.config import with_overrides
from lilac.agents.lilac import ALGORITHM_1_SWITCHES, LILACAgent, LILACConfig
from lilac.agents.ppo import PPOAgent, PPOConfig
from lilac.agents.sac import SACAgent, SACConfig
from lilac.agents.slac import SLACAgent, SLACConfig

_SAWYER = {"hidden": [256, 256, 256], "latent_dim": 8, "encoder_hidden": [64, 64], "decoder_hidden": [64, 64],
           "beta1": "step:10000:0:1", "beta2": "ramp:10000:0:1e-6:1", "z1_dim": 16, "z2_dim": 8}
_CHEETAH = {"hidden": [256, 256], "latent_dim": 40, "encoder_hidden": [512], "decoder_hidden": [512],
            "beta1": "step:50000:0:1", "beta2": "ramp:10000:0:1e-6:1", "z1_dim": 64, "z2_dim": 32}

#: Appendix B, by environment id. SAC-family configs take the fields they have (``hidden``).
PAPER_PRESETS: dict[str, dict[str, Any]] = {
    "lilac/SawyerReach-v0": _SAWYER,
    # Our point-mass twin of Sawyer Reaching takes its preset.
    "lilac/PointReach-v0": _SAWYER,
    "lilac/HalfCheetahVel-v0": _CHEETAH,
    "lilac/HalfCheetahWindVel-v0": _CHEETAH,
    "lilac/MinitaurMass-v0": {"hidden": [256, 256], "latent_dim": 40, "encoder_hidden": [512, 512],
                              "decoder_hidden": [512, 512], "beta1": "step:10000:0:1",
                              "beta2": "step:10000:0:1e-6", "z1_dim": 64, "z2_dim": 32},
    "lilac/OpenWorld-v0": {"hidden": [256, 256], "latent_dim": 8, "encoder_hidden": [64, 64],
                           "decoder_hidden": [64, 64], "beta1": "constant:0",
                           "beta2": "ramp:10000:1e-5:1e-5:1", "z1_dim": 16, "z2_dim": 8},
}


#: Named presets: per algorithm, the values laid over the environment's Appendix B entry.
PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "paper": {"lilac": ALGORITHM_1_SWITCHES},
}


@dataclass(frozen=True)
class Algorithm:
    config: type
    agent: type
    oracle: bool
    description: str


ALGORITHMS: dict[str, Algorithm] = {
    "lilac": Algorithm(LILACConfig, LILACAgent, False, "LILAC (Xie, Harrison & Finn 2020)"),
    "sac": Algorithm(SACConfig, SACAgent, False, "soft actor-critic (Haarnoja et al. 2018)"),
    "oracle": Algorithm(SACConfig, SACAgent, True, "SAC observing the true task (oracle=True)"),
    "slac": Algorithm(SLACConfig, SLACAgent, False, "SLAC (Lee et al. 2019)"),
    "ppo": Algorithm(PPOConfig, PPOAgent, False, "PPO (Schulman et al. 2017)"),
}


def algorithm(name: str) -> Algorithm:
    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; available: {sorted(ALGORITHMS)}")
    return ALGORITHMS[name]


def known_hyperparameters() -> set[str]:
    """Every hyperparameter some algorithm has."""
    return set().union(*(a.config.__dataclass_fields__ for a in ALGORITHMS.values()))


def taken_by(algo: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``values`` that ``algo``'s config has: a setting shared by algorithms serves each."""
    fields = algorithm(algo).config.__dataclass_fields__
    return {name: value for name, value in values.items() if name in fields}


def resolve_config(env_id: str, algo: str, overrides: Mapping[str, Any] | None = None,
                   preset: str = "default") -> Any:
    """The algorithm's defaults, the environment's Appendix B entry, then ``preset``, then ``overrides``."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; available: {sorted(PRESETS)}")
    base = algorithm(algo).config()
    appendix_b = PAPER_PRESETS.get(env_id, {})
    # An entry serves every algorithm, each taking the fields it has; a field none has is a mistake.
    if set(appendix_b) - known_hyperparameters():
        raise ValueError(f"the Appendix B entry of {env_id} names hyperparameters no algorithm has: "
                         f"{sorted(set(appendix_b) - known_hyperparameters())}")
    appendix_b = taken_by(algo, appendix_b)
    return with_overrides(with_overrides(with_overrides(base, appendix_b), PRESETS[preset].get(algo, {})),
                          dict(overrides or {}))
