"""DIPP: a diffusion-based potential planner for Object-Goal Navigation that maps while it navigates."""

__version__ = "0.1.0"


def _register_gym_env() -> None:
    # gymnasium.make("dipp/ObjectNav-v0", ...) works after ``import dipp``; the env itself is imported
    # only when made (a string entry point), so this costs the gymnasium import alone.
    from gymnasium.envs.registration import register, registry

    if "dipp/ObjectNav-v0" not in registry:
        register(id="dipp/ObjectNav-v0", entry_point="dipp.sim.gym_env:ObjectNavGymEnv")


_register_gym_env()
