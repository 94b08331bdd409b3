"""The segmenter that seeds new bodies, chosen by ``[segmentation] method``."""

from __future__ import annotations

from omip_py.config import AvpedConfig, SegmentationConfig
from omip_py.levels.segmentation.avped import AvpedSegmenter
from omip_py.levels.segmentation.base import Segmenter
from omip_py.levels.segmentation.delaunay import DelaunaySegmenter
from omip_py.levels.segmentation.lle import LleSegmenter
from omip_py.levels.segmentation.subspace import SubspaceSegmenter

__all__ = ["make_segmenter"]


def make_segmenter(config: AvpedConfig | None = None) -> Segmenter:
    """The segmenter of a configuration.

    Args:
        config: a ``SegmentationConfig`` (its ``method`` picks the segmenter), or a plain
            ``AvpedConfig`` (AVPED); None: AVPED with its defaults.

    Returns:
        A new segmenter.
    """
    if not isinstance(config, SegmentationConfig):
        return AvpedSegmenter(config or AvpedConfig())
    if config.method == "lle":
        return LleSegmenter(config.lle)
    if config.method == "subspace":
        return SubspaceSegmenter(config.subspace)
    if config.method == "delaunay":
        return DelaunaySegmenter(config.delaunay.threshold_m, config.delaunay.min_history)
    return AvpedSegmenter(config)
