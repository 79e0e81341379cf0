"""habitbench: a benchmark for robots that share control between habits and planning."""

from habitbench.version import __version__

__all__ = ["__version__", "register_envs"]


def register_envs() -> list[str]:
    """Register the Gymnasium ids ``habitbench/ConveyorPush-v0`` and ``habitbench/<task>-v0``
    for every task registered now (idempotent; returns the ids this call added).

    ``import habitbench`` calls it; call it again after installing a package that registers
    a task by entry point, and ``gymnasium.make("habitbench/<task>-v0")`` finds that task too.
    Without gymnasium installed there is nothing to register.
    """
    try:
        import gymnasium  # noqa: F401
    except ImportError:
        return []
    from habitbench.loop.gym_env import register_envs as register

    return register()


register_envs()
