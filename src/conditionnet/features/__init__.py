"""Cache of frozen image-encoder tokens per camera video and frame (see `conditionnet.features.cache`).

    from conditionnet.features import FeatureCache
    cache = FeatureCache.build(data_dir, enc)   # computes missing labelled frames, resumable
    cache = FeatureCache.open(data_dir, enc)    # raises FeaturesMissingError if not computed
    cache.tokens(episode_id, camera, frame)     # float16 (257, 384)
    check_cache(data_dir, enc.cache_key)        # cached / stale / missing per episode, encodes nothing

Importing this package does not import torch (the dataset validator reads cache status through it).
"""

from conditionnet.features.cache import BuildStats, FeatureCache, FeaturesMissingError, labelled_frames
from conditionnet.features.store import CacheStatus, check_cache, format_status, sibling_dtype_key

__all__ = [
    "BuildStats",
    "CacheStatus",
    "FeatureCache",
    "FeaturesMissingError",
    "check_cache",
    "format_status",
    "labelled_frames",
    "sibling_dtype_key",
]
