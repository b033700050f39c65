"""Transitional: AdvW's squashed Gaussian now lives in :mod:`qdot.networks.policy` and SAC in
:mod:`qdot.behaviour.sac`. This module only keeps AdvW's import working until it imports
``qdot.networks.policy`` directly."""

from qdot.networks.policy import SquashedGaussianActor, sample_squashed

__all__ = ["SquashedGaussianActor", "sample_squashed"]
