"""Reinforcement-learning environments on quadsim's worlds (docs/rl.md), and a trained policy as a plug-in controller.

Importing the package registers the Gymnasium ids (where Gymnasium is installed, the ``[envs]`` extra):

* ``quadsim/FormationHover-v0``: one learning vehicle in the paper's triangle on MuJoCo, the others flying
  ``nominal`` on the model's policies; ``gymnasium.make_vec`` gives the batched
  :class:`~quadsim.envs.vector_env.FormationHoverVectorEnv`;
* ``quadsim/FormationHoverF450-v0``: the same on the F450 airframe.

Keyword arguments of ``gymnasium.make`` are :class:`~quadsim.envs.config.EnvConfig`'s fields.
"""

try:
    import gymnasium
except ImportError:  # the adapter (quadsim.envs.policy_controller) flies without it
    gymnasium = None

if gymnasium is not None:
    for _id, _kwargs in (
        ("quadsim/FormationHover-v0", {}),
        ("quadsim/FormationHoverF450-v0", {"overrides": ("airframe=models/f450/f450.xml",)}),
    ):
        if _id not in gymnasium.registry:
            gymnasium.register(
                id=_id,
                entry_point="quadsim.envs.formation_env:FormationHoverEnv",
                vector_entry_point="quadsim.envs.vector_env:FormationHoverVectorEnv",
                kwargs=_kwargs,
                disable_env_checker=False,
            )
