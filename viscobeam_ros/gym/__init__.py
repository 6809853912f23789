"""Gymnasium environments on the compiled core: ``viscobeam/FlexibleArm-v0`` and its native
vector environment (the optional extra ``gym``; docs/gym.md).

Importing this package registers the environment; so does :func:`register_envs`, the
``gymnasium.envs`` entry point of setup.py (Gymnasium 1.x loads no entry points itself:
``gymnasium.make("viscobeam_ros.gym:viscobeam/FlexibleArm-v0")`` imports this package).
"""

from __future__ import annotations

#: The environment's id.
ENV_ID = "viscobeam/FlexibleArm-v0"


def register_envs() -> None:
    """Register :data:`ENV_ID` (its ``entry_point`` and ``vector_entry_point``) in
    Gymnasium's registry, once."""
    from gymnasium.envs.registration import register, registry
    if ENV_ID in registry:
        return
    register(id=ENV_ID, entry_point="viscobeam_ros.gym.env:FlexibleArmEnv",
             vector_entry_point="viscobeam_ros.gym.vector:FlexibleArmVectorEnv",
             disable_env_checker=False)


register_envs()
