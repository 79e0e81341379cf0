"""The decision layer: habitual and flexible experts and the meta-controllers between them.

Knows states, actions, rewards and time costs; never the simulator, ROS or the CLI.
"""

from decision.base import (
    Consult,
    Decision,
    Expert,
    MetaController,
    NoParams,
    Proposal,
    build_params,
    describe_params,
    param,
)
from decision.errors import (
    DecisionError,
    NonFiniteReward,
    ParameterError,
    PluginFault,
    PluginNotFound,
)
from decision.layer import DecisionLayer
from decision.perception import MemoryPerception, StateIndex
from decision.softmax import sample_index, softmax
from decision.timing import TIME_MODELS, TimeModel

__all__ = [
    "TIME_MODELS",
    "Consult",
    "Decision",
    "DecisionError",
    "DecisionLayer",
    "Expert",
    "MemoryPerception",
    "MetaController",
    "NonFiniteReward",
    "NoParams",
    "ParameterError",
    "PluginFault",
    "PluginNotFound",
    "Proposal",
    "StateIndex",
    "TimeModel",
    "build_params",
    "describe_params",
    "param",
    "sample_index",
    "softmax",
]
