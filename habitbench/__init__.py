"""habitbench: a benchmark for robots that share control between habits and planning."""

__version__ = "0.1.0"


def _register_gym_env() -> None:
    """Register ``habitbench/ConveyorPush-v0`` with Gymnasium without importing it eagerly.

    Importing gymnasium costs ~0.25 s, which every ``habitbench`` command would pay. If it is
    already imported we register now; otherwise a one-shot import hook registers the env the
    moment gymnasium is imported (``gymnasium.make("habitbench:habitbench/ConveyorPush-v0")``
    also works, by importing this package first).
    """
    import importlib.abc
    import importlib.util
    import sys

    if "gymnasium" in sys.modules:
        from habitbench.gym_env import register

        register()
        return

    class _AfterGymnasium(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):  # type: ignore[no-untyped-def]
            if name != "gymnasium":
                return None
            sys.meta_path.remove(self)
            spec = importlib.util.find_spec(name)
            if spec is None or spec.loader is None:
                return spec
            exec_module = spec.loader.exec_module

            def exec_and_register(module):  # type: ignore[no-untyped-def]
                exec_module(module)
                from habitbench.gym_env import register

                register()

            spec.loader.exec_module = exec_and_register  # type: ignore[method-assign]
            return spec

    sys.meta_path.insert(0, _AfterGymnasium())


_register_gym_env()
