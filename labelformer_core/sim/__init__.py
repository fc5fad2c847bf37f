"""LiDAR simulator: procedural (``urban``, ``highway``) and AV2-replay snippets written as labelled AV2 logs
(``simulate_snippet``, ``snippet.py``)."""

from labelformer_core.sim.sensor import LidarRig, av2_rig, highway128_rig, rig_by_name
from labelformer_core.sim.snippet import SnippetResult, simulate_snippet

__all__ = ["LidarRig", "SnippetResult", "av2_rig", "highway128_rig", "rig_by_name", "simulate_snippet"]
