"""One expert alone: the paper's "individual expert" runs. The smallest plugin to copy."""

from __future__ import annotations

from decision.base import Consult, Decision, MetaController


class OnlyHabitual(MetaController):
    """Always the habitual expert (MF)."""

    name = "mf"
    roles = {"mf": "mf"}

    def decide(self, state: int, consult: Consult) -> Decision:
        return self.follow("mf", consult("mf"))


class OnlyFlexible(MetaController):
    """Always the flexible expert (MB)."""

    name = "mb"
    roles = {"mb": "mb"}

    def decide(self, state: int, consult: Consult) -> Decision:
        return self.follow("mb", consult("mb"))
