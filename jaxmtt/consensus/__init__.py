"""Distributed tracking: proximity graph, track-to-track association, consensus of information."""

from jaxmtt.consensus.fusion import SHARE_MODES, associate_tracks, consensus
from jaxmtt.consensus.graph import WEIGHT_KINDS, consensus_weights, degrees, proximity_graph

__all__ = [
    "SHARE_MODES",
    "WEIGHT_KINDS",
    "associate_tracks",
    "consensus",
    "consensus_weights",
    "degrees",
    "proximity_graph",
]
