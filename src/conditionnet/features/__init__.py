"""Cache of frozen image-encoder tokens per dataset frame (see `conditionnet.features.cache`).

    from conditionnet.features import FeatureCache
    cache = FeatureCache.build(data_dir, enc)   # computes missing labelled frames, resumable
    cache = FeatureCache.open(data_dir, enc)    # raises FeaturesMissingError if not computed
    cache.tokens(episode_id, camera, frame)     # float16 (257, 384)
"""

from conditionnet.features.cache import BuildStats, FeatureCache, FeaturesMissingError, labelled_frames

__all__ = ["BuildStats", "FeatureCache", "FeaturesMissingError", "labelled_frames"]
