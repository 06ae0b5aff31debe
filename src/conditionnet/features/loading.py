"""The encoders and token source a run's config names: one place that turns `features.*` settings into objects.

Training, evaluation and the Predictor all call these, so a run is always read with the encoders it was
trained with. The config is read by attribute (`cfg.features`, `cfg.model`, `cfg.seed`, `cfg.progress`):
this module sits below the run configuration and does not import it.
"""

from __future__ import annotations

import logging
from pathlib import Path

log = logging.getLogger(__name__)


class FeatureSettingsError(ValueError):
    """A run's feature settings do not fit its model or its dataset; the message says which setting to change."""


def load_text_encoder_for(cfg, training: bool = False):
    """The text encoder of `cfg.features` (``hash``: the weight-free test double), checked against the weights
    key training recorded (`features.text_weights`, empty in runs from before it was recorded); outside
    `training`, with the text normaliser of `features.text_normaliser` in front of it."""
    encoder = _run_text_encoder(cfg)
    expected = getattr(cfg.features, "text_weights", "")
    if expected and encoder.cache_key != expected:
        raise FeatureSettingsError(
            f"features.text_weights: the run's text was embedded with {expected}, but {encoder.source} gives "
            f"{encoder.cache_key}; set features.text_path to the encoder folder the run was trained with"
        )
    normaliser = getattr(cfg.features, "text_normaliser", "")
    snap = bool(getattr(cfg.features, "text_snap", False))
    if snap and not normaliser:
        raise FeatureSettingsError(
            "features.text_snap: snaps a text normaliser's embeddings to its anchors, and features.text_normaliser "
            "is empty; set features.text_normaliser to a normaliser folder or features.text_snap to false"
        )
    if not normaliser or training:
        return encoder
    from conditionnet.encoders.text import TextEncoder, load_text_normaliser

    if not isinstance(encoder, TextEncoder):
        raise FeatureSettingsError(
            f"features.text_normaliser: a text normaliser adapts a sentence encoder (minilm or mpnet), not "
            f"features.text_encoder={cfg.features.text_encoder}; set features.text_normaliser to ''"
        )
    return load_text_normaliser(normaliser, encoder, snap)


def use_text_normaliser(cfg, normaliser: str | None) -> None:
    """Read a loaded run's action text through ``normaliser`` in place of its `features.text_normaliser`: None
    keeps the run's setting, "" the bare text encoder (and no snapping, which needs a normaliser), a folder that
    normaliser, snapped as the run's `features.text_snap` says (`conditionnet ... --text-normaliser`)."""
    if normaliser is None:
        return
    cfg.features.text_normaliser = normaliser
    if not normaliser:
        cfg.features.text_snap = False


def _run_text_encoder(cfg):
    if cfg.features.text_encoder == "hash":
        from conditionnet.testing import HashTextEncoder

        return HashTextEncoder(cfg.model.text_dim)
    from conditionnet.encoders import load_text_encoder

    return load_text_encoder(cfg.features.text_encoder, cfg.features.text_path or None)


def load_image_encoder_for(cfg, dtype: str | None = None):
    """The frozen backbone the run's features come from (weights, input size of `cfg.features`); its precision
    is `cfg.features.image_dtype` unless ``dtype`` is given (inference passes "auto": the hardware decides)."""
    from conditionnet.encoders import load_image_encoder

    f = cfg.features
    return load_image_encoder(weights=f.image_weights or None, dtype=dtype or f.image_dtype, image_size=f.image_size)


def other_feature_settings(data_dir: str | Path, encoder) -> list[dict]:
    """Encoder descriptions of the dataset's caches made with another backbone or input size than ``encoder``."""
    import json

    from conditionnet.features.store import features_dir

    found = []
    for index in sorted(features_dir(data_dir).glob("*/index.json")):
        try:
            info = json.loads(index.read_text(encoding="utf-8"))["encoder"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if (info.get("image_size"), info.get("weights_sha256")) != (encoder.image_size, encoder.weights_sha256):
            found.append(info)
    return found


class ViewedTokens:
    """The clean cache plus its augmented views: ``tokens`` reads the clean tokens, ``view_tokens`` view ``v``
    (1-based) where that view holds the frame, else the clean tokens (views may cover a share of the frames)."""

    def __init__(self, clean, views: list):
        self.clean, self.views = clean, views
        self.encoder_info = getattr(clean, "encoder_info", {})

    def tokens(self, episode_id: str, camera: str, frame: int):
        return self.clean.tokens(episode_id, camera, frame)

    def tokens_many(self, episode_id: str, camera: str, frames):
        return self.clean.tokens_many(episode_id, camera, frames)

    def view_tokens(self, view: int, episode_id: str, camera: str, frame: int):
        cache = self.views[view - 1]
        if cache.has(episode_id, camera, frame):
            return cache.tokens(episode_id, camera, frame)
        return self.clean.tokens(episode_id, camera, frame)

    def __len__(self) -> int:
        return len(self.clean)


def open_views(cfg, data_dir: str | Path, clean) -> ViewedTokens:
    """``clean`` with the ``cfg.features.augment_views`` augmented views of the dataset's cache."""
    from conditionnet.encoders.augment import AugmentedEncoder
    from conditionnet.features.cache import FeatureCache, FeaturesMissingError

    enc = load_image_encoder_for(cfg)
    views = []
    for v in range(1, cfg.features.augment_views + 1):
        try:
            views.append(FeatureCache.open(data_dir, AugmentedEncoder(enc, v), require=None, accept_other_dtype=False))
        except FeaturesMissingError:
            raise FeaturesMissingError(
                f"{Path(data_dir) / 'features'}: no augmented view {v} for features.augment_views="
                f"{cfg.features.augment_views}; make them with `conditionnet features {data_dir} --image-size "
                f"{enc.image_size} --augment-views {cfg.features.augment_views}`, or set features.augment_views=0"
            ) from None
    covered = [len(c) for c in views]
    log.info("augmented views: %s frames cached per view (clean: %d)", covered, len(clean))
    return ViewedTokens(clean, views)


def open_token_source(cfg, data_dir: str | Path, ds, strict_settings: bool = False, views: bool = False):
    """The dataset's feature cache for the configured image encoder (built once if missing and allowed).

    ``strict_settings`` (evaluation): when the dataset has features only from another backbone or input size,
    raise FeatureSettingsError naming the command that makes the right ones, rather than encode it again.
    ``views`` (training): with ``features.augment_views`` > 0, a ViewedTokens of the cache and its views.
    """
    source = _open_clean(cfg, data_dir, ds, strict_settings)
    if views and getattr(cfg.features, "augment_views", 0) > 0 and cfg.features.source != "synthetic":
        return open_views(cfg, data_dir, source)
    return source


def _open_clean(cfg, data_dir: str | Path, ds, strict_settings: bool):
    if cfg.features.source == "synthetic":
        from conditionnet.testing import SyntheticTokens

        return SyntheticTokens(ds, cfg.model.num_tokens, cfg.model.token_dim, seed=cfg.seed)
    from conditionnet.features.cache import FeatureCache, FeaturesMissingError

    enc = load_image_encoder_for(cfg)
    patches = getattr(cfg.model, "num_patches", None)
    if patches is not None and patches != enc.num_tokens - 1:
        side = enc.image_size // enc.config.patch_size
        raise FeatureSettingsError(
            f"model.num_patches={patches} does not match features.image_size={enc.image_size} ({side} x {side} = "
            f"{enc.num_tokens - 1} patches); set model.num_patches={enc.num_tokens - 1}, or features.image_size "
            "to the size the model was built for"
        )
    try:
        return FeatureCache.open(data_dir, enc)
    except FeaturesMissingError as exc:
        others = other_feature_settings(data_dir, enc) if strict_settings else []
        if others:
            made = ", ".join(
                sorted(
                    {
                        f"{o.get('image_size')} px ({o.get('name')}, weights {str(o.get('weights_sha256'))[:16]})"
                        for o in others
                    }
                )
            )
            raise FeatureSettingsError(
                f"{Path(data_dir) / 'features'}: its features were made at {made}, but this model needs "
                f"{enc.image_size} px ({enc.name}, weights {enc.weights_sha256[:16]}); compute them with "
                f"`conditionnet features {data_dir} --image-size {enc.image_size}`"
            ) from None
        if not cfg.features.build_if_missing:
            raise FeaturesMissingError(f"{exc} (or set features.build_if_missing=true)") from None
        log.info("feature cache missing or incomplete; computing it once (%s)", exc)
        return FeatureCache.build(data_dir, enc, progress=cfg.progress)
