"""Load a trained run and predict condition probabilities for frames and actions.

    from conditionnet.prediction import Predictor
    pred = Predictor.from_run("runs/full")
    probs = pred.predict(images, ["open drawer", "close drawer"])   # (N, A, 3): the run's action sentences
    # columns: CONDITION_CLASSES = (precondition, effect, unsatisfied)

Per frame the backbone and the State Transformer run once and the Condition Transformer once per
action (all actions of a frame in one batch); action embeddings are computed once per string and kept
by the Predictor. For a monitor that already has backbone tokens: `state = pred.encode_state(tokens)`
then `pred.condition(state, actions)`.

Weights are read from `model.safetensors` only (never a pickle); the architecture from `config.yaml`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence

import numpy as np
import torch

from conditionnet.datasets import CONDITION_CLASSES
from conditionnet.precision import autocast, autocast_copy, resolve_precision
from conditionnet.runs import load_run

log = logging.getLogger(__name__)


class Predictor:
    """Condition probabilities for (frame, action) pairs from a trained model."""

    classes = CONDITION_CLASSES

    def __init__(
        self,
        model: torch.nn.Module,
        config,
        text_encoder=None,
        image_encoder=None,
        amp: str = "auto",
        backbone_runtime: str = "auto",
        config_path: str | os.PathLike | None = None,
    ):
        if backbone_runtime not in ("auto", "torch"):
            raise ValueError(f"backbone_runtime must be 'auto' or 'torch', got {backbone_runtime!r}")
        self.backbone_runtime = backbone_runtime
        self.model = model.eval()
        self.config = config
        self._text_encoder = text_encoder
        self._image_encoder = image_encoder
        # Inference precision follows the machine that runs it, not the one that trained the run:
        # "auto" is bf16 only where the CPU computes bf16 natively (conditionnet.precision).
        self.amp = resolve_precision(amp, "cpu", what="predictor")
        # what runs: under bf16 a copy with pre-cast matmul weights (same outputs, no per-call casts),
        # taken here: later changes to `model` are not seen, so make a new Predictor after training more
        self._infer = autocast_copy(self.model, self.amp)
        self._text: dict[str, torch.Tensor] = {}
        self.config_path = config_path  # the run's config.yaml, named in setting errors

    @classmethod
    def from_run(
        cls,
        run_dir: str | os.PathLike,
        text_encoder=None,
        image_encoder=None,
        amp: str = "auto",
        backbone_runtime: str = "auto",
        text_normaliser: str | None = None,
    ) -> Predictor:
        """The Predictor of the run in `run_dir` (`of_run`)."""
        return cls.of_run(load_run(run_dir), text_encoder, image_encoder, amp, backbone_runtime, text_normaliser)

    @classmethod
    def of_run(
        cls,
        run,
        text_encoder=None,
        image_encoder=None,
        amp: str = "auto",
        backbone_runtime: str = "auto",
        text_normaliser: str | None = None,
    ) -> Predictor:
        """The Predictor of a loaded run (`conditionnet.runs.load_run`); `text_normaliser` reads its action text
        through another normaliser folder, or "" the bare encoder (None: the run's own;
        `features.loading.use_text_normaliser`, which changes `run.config`), loaded here."""
        from conditionnet.features.loading import use_text_normaliser

        use_text_normaliser(run.config, text_normaliser)
        config_path = run.run_dir / "config.yaml"
        predictor = cls(run.model, run.config, text_encoder, image_encoder, amp, backbone_runtime, config_path)
        if text_normaliser is not None:  # a normaliser in place of the run's is read now, before any frame
            log.info("action text read by %s", predictor.text_encoder.source)
        return predictor

    # -- encoders (loaded on first use) ----------------------------------------------------------
    @property
    def text_encoder(self):
        if self._text_encoder is None:
            from conditionnet.features.loading import FeatureSettingsError, load_text_encoder_for

            try:
                self._text_encoder = load_text_encoder_for(self.config)
            except FeatureSettingsError as exc:
                if self.config_path is None:
                    raise
                raise FeatureSettingsError(f"{self.config_path}: {exc}") from None
        return self._text_encoder

    @property
    def image_encoder(self):
        if self._image_encoder is None:
            from conditionnet.features.loading import load_image_encoder_for

            encoder = load_image_encoder_for(self.config, dtype=self.amp)
            if self.backbone_runtime == "auto":
                # fp32 on a CPU: torch or onnxruntime, whichever was measured faster here (same tokens)
                from conditionnet.encoders.runtime import fastest_exact_backbone

                encoder = fastest_exact_backbone(encoder)
            self._image_encoder = encoder
        return self._image_encoder

    def _autocast(self):
        return autocast(self.amp)

    def embed_actions(self, actions: Sequence[str]) -> torch.Tensor:
        """(A, text_dim) embeddings; each distinct string is encoded once per Predictor."""
        actions = [" ".join(a.split()) for a in actions]
        missing = [a for a in dict.fromkeys(actions) if a not in self._text]
        if missing:
            for a, e in zip(missing, self.text_encoder.encode(missing)):
                self._text[a] = e.float()
        return torch.stack([self._text[a] for a in actions])

    # -- the two stages -------------------------------------------------------------------------
    @torch.inference_mode()
    def encode_state(self, tokens: torch.Tensor):
        """Backbone tokens (N, 257, D) -> the model's per-frame state (reuse it for any number of actions)."""
        with self._autocast():
            return self._infer.encode_state(torch.as_tensor(tokens).float())

    @torch.inference_mode()
    def condition(self, state, actions: Sequence[str] | torch.Tensor) -> np.ndarray:
        """Probabilities (N, A, 3) for a state from encode_state and A actions (strings or embeddings)."""
        text = actions if torch.is_tensor(actions) else self.embed_actions(actions)
        with self._autocast():
            logits = self._infer.condition(state, text)
        return torch.softmax(logits.float(), dim=-1).numpy()

    def predict_tokens(self, tokens: torch.Tensor, actions: Sequence[str], batch_size: int = 64) -> np.ndarray:
        tokens = torch.as_tensor(tokens)
        if tokens.dim() == 2:
            tokens = tokens.unsqueeze(0)
        text = self.embed_actions(actions)
        out = [
            self.condition(self.encode_state(tokens[i : i + batch_size]), text)
            for i in range(0, tokens.shape[0], batch_size)
        ]
        return np.concatenate(out) if out else np.zeros((0, len(actions), len(self.classes)), np.float32)

    def predict(self, images, actions: Sequence[str], batch_size: int = 32) -> np.ndarray:
        """uint8 RGB frames ((N, H, W, 3) array, one (H, W, 3) frame, or a list) x actions -> (N, A, 3)."""
        if isinstance(actions, str):
            actions = [actions]
        if isinstance(images, (np.ndarray, torch.Tensor)) and images.ndim == 3:
            images = images[None]  # one frame
        tokens = self.image_encoder.encode(images, batch_size=batch_size)
        return self.predict_tokens(tokens, actions, batch_size=batch_size)
