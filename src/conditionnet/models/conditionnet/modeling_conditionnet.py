"""ConditionNET (Sliwowski & Lee), the whole model in one file.

    frame ──frozen DINOv2──► F = [f1 … f256] (cached)            action text ──frozen encoder──► t
    [cls, f1 … f256] + sinusoidal PE ──State Transformer──► [cls^, f1^ … f256^]
    [s = W_t·t, f1^ … f256^] ──Condition Transformer──► E (output at s's position) ──MLP──► 3 logits
                                                                     (precondition, effect, unsatisfied)

The State Transformer depends only on the frame, so for monitoring it runs once per frame
(`encode_state`) and the Condition Transformer runs once per action on the shared state (`condition`).
Training (`forward`) sees triplets (I-, I+, a) and adds the consistency loss between
e_a = cls^(I+) - cls^(I-) and the paraphrased action embedding.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from conditionnet.models.losses import supervised_contrastive

from .configuration_conditionnet import ConditionNetConfig


def symmetric_info_nce(
    e: torch.Tensor, s: torch.Tensor, mask: torch.Tensor, logit_scale: torch.Tensor | float
) -> torch.Tensor:
    """The paper's masked, symmetric InfoNCE (its Eq. 2), verbatim:

        L = -1/B Σ_i 1(i) log( exp(S_ii/τ) / Σ_k 1(k) exp(S_ik/τ) )
            -1/B Σ_j 1(j) log( exp(S_jj/τ) / Σ_k 1(k) exp(S_kj/τ) ),   S_ij = cos(e_i, s_j)

    e: (B, D) state changes e_a, s: (B, D) paraphrased text features, mask: (B,) bool indicator 1(i)
    (successful triplets), logit_scale = 1/τ. Masked rows/columns leave both the sums and denominators.
    """
    b = e.shape[0]
    mask = mask.to(torch.bool)
    sim = F.normalize(e.float(), dim=-1) @ F.normalize(s.float(), dim=-1).T * logit_scale
    neg_inf = torch.finfo(sim.dtype).min
    sim = sim.masked_fill(~mask[None, :], neg_inf)  # drop k with 1(k) = 0 from row denominators
    row = torch.diagonal(sim) - torch.logsumexp(sim, dim=1)
    sim_t = F.normalize(e.float(), dim=-1) @ F.normalize(s.float(), dim=-1).T * logit_scale
    sim_t = sim_t.masked_fill(~mask[:, None], neg_inf)  # column denominators: over k with 1(k) = 1
    col = torch.diagonal(sim_t) - torch.logsumexp(sim_t, dim=0)
    zero = torch.zeros((), dtype=sim.dtype, device=sim.device)
    row = torch.where(mask, row, zero)
    col = torch.where(mask, col, zero)
    return -(row.sum() + col.sum()) / b


# SupCon's temperature (Khosla et al. 2020 report 0.1 as their best on image classes)
TEXT_CONTRAST_TEMPERATURE = 0.1


def sinusoidal_positions(num_positions: int, dim: int) -> torch.Tensor:
    """The fixed sine/cosine table of Vaswani et al. (2017): (num_positions, dim)."""
    position = torch.arange(num_positions, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(num_positions, dim)
    table[:, 0::2] = torch.sin(position * freq)
    table[:, 1::2] = torch.cos(position * freq)[:, : dim // 2]
    return table


class SelfAttention(nn.Module):
    def __init__(self, cfg: ConditionNetConfig):
        super().__init__()
        self.num_heads = cfg.num_heads
        self.qkv = nn.Linear(cfg.width, 3 * cfg.width)
        self.proj = nn.Linear(cfg.width, cfg.width)
        self.attn_dropout = cfg.attn_dropout
        self.resid_dropout = nn.Dropout(cfg.dropout)

    def heads(self, t: torch.Tensor) -> torch.Tensor:
        """(B, N, k*W) projections -> (k, B, heads, N, W/heads)."""
        b, n, kw = t.shape
        k = kw // self.proj.in_features
        return t.view(b, n, k, self.num_heads, -1).permute(2, 0, 3, 1, 4)

    def forward(
        self, x: torch.Tensor | None, first_token_only: bool = False, qkv: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Self-attention over x; with `first_token_only`, only token 0 queries (keys/values: all tokens).

        `qkv`: this layer's (B, N, 3W) projections of x, computed by the caller (x is then not read).
        """
        if qkv is not None:
            q, k, v = self.heads(qkv)
        elif first_token_only:
            # the other tokens' queries would be thrown away: project token 0's query alone
            c = x.shape[-1]
            w, bias = self.qkv.weight, self.qkv.bias
            (q,) = self.heads(F.linear(x[:, :1], w[:c], bias[:c]))
            k, v = self.heads(F.linear(x, w[c:], bias[c:]))
        else:
            q, k, v = self.heads(self.qkv(x))
        if first_token_only:
            q = q[:, :, :1]
        b = q.shape[0]
        c = self.proj.in_features
        # SDPA uses the fused CPU kernel and keeps bf16 under autocast (3x faster than fp32 here).
        y = F.scaled_dot_product_attention(q, k, v, dropout_p=self.attn_dropout if self.training else 0.0)
        return self.resid_dropout(self.proj(y.transpose(1, 2).reshape(b, q.shape[2], c)))

    def forward_prefixed(self, qkv_prefix: torch.Tensor, qkv_shared: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Attention outputs of the N*A sequences [prefix[n, a], shared[n, 0], ...] without building them.

        qkv_prefix: (N, A, 3W) projections of one token per (frame, action); qkv_shared: (N, L, 3W) of the L
        tokens every action of a frame shares. Returns (prefix outputs (N, A, W), shared outputs (N, A, L, W)).

        A shared token's query sees the L shared keys, the same for every action, plus one key per action.
        Its softmax over the 1+L keys is the shared softmax merged with that one score t by log-sum-exp:
        with lse the shared scores' log-sum-exp and O the shared softmax's output, the output is
        sigmoid(lse - t) * O + sigmoid(t - lse) * v_a, per head. So the L x L scores, O and its output
        projection are computed once per frame, and per action only the L scores against the action's
        key. The projection is split per head (P = [P_1 ... P_H]): proj(concat_h z_h) = sum_h P_h z_h + b,
        and the merge weights differ per head, so P_h O_h (L x W per head, once per frame) and P_h v_a
        (once per action) are combined with the weights: L*H*W multiply-adds per action instead of the
        L*W*W of projecting every action's outputs.

        Runs in fp32, also under autocast: the per-frame part costs one sequence's attention and the
        per-action part is small, so full precision is cheap here, and scores rounded to bf16 before the
        exponential would lose more than the plain path's fused kernel, which keeps them in fp32. Under
        autocast the projection's parameters are first rounded to the autocast dtype, as autocast rounds
        them for a `linear`: the outputs then do not depend on whether they are stored in fp32 or were
        pre-cast (`conditionnet.precision.autocast_copy`).
        Attention dropout is not supported here (`Encoder.forward_prefixed` takes the plain path then).
        """
        n, a = qkv_prefix.shape[:2]
        c = self.proj.in_features
        heads, d = self.num_heads, c // self.num_heads
        scale = d**-0.5
        device = qkv_prefix.device.type
        low = torch.get_autocast_dtype(device) if torch.is_autocast_enabled(device) else None
        weight, bias = ((p if low is None else p.to(low)).float() for p in (self.proj.weight, self.proj.bias))
        with torch.autocast(device, enabled=False):
            qp, kp, vp = self.heads(qkv_prefix.float())  # (N, H, A, d)
            qs, ks, vs = self.heads(qkv_shared.float())  # (N, H, L, d)
            per_head = weight.view(-1, heads, d).permute(1, 2, 0)  # P_h^T: (H, d, W)
            # shared tokens' queries: the shared part once per frame
            scores = (qs @ ks.transpose(-1, -2)) * scale  # (N, H, L, L)
            lse = torch.logsumexp(scores, dim=-1, keepdim=True)  # (N, H, L, 1)
            shared_out = torch.exp(scores - lse) @ vs  # (N, H, L, d)
            shared_proj = shared_out @ per_head  # (N, H, L, W): P_h O_h
            # ... merged with each action's key
            t = (qs @ kp.transpose(-1, -2)) * scale  # (N, H, L, A)
            w_shared, w_action = torch.sigmoid(lse - t), torch.sigmoid(t - lse)
            action_proj = vp @ per_head  # (N, H, A, W): P_h v_a
            y_shared = (
                torch.einsum("nhla,nhlw->nalw", w_shared, shared_proj)
                + torch.einsum("nhla,nhaw->nalw", w_action, action_proj)
                + bias
            )
            # the prefix token's own query attends over itself and the shared tokens
            own = torch.cat([(qp * kp).sum(-1, keepdim=True), qp @ ks.transpose(-1, -2)], dim=-1) * scale
            p = torch.softmax(own, dim=-1)  # (N, H, A, 1+L)
            y_prefix = F.linear((p[..., :1] * vp + p[..., 1:] @ vs).transpose(1, 2).reshape(n, a, c), weight, bias)
        return self.resid_dropout(y_prefix), self.resid_dropout(y_shared)


class MLP(nn.Module):
    def __init__(self, cfg: ConditionNetConfig):
        super().__init__()
        hidden = int(cfg.width * cfg.mlp_ratio)
        self.fc = nn.Linear(cfg.width, hidden)
        self.proj = nn.Linear(hidden, cfg.width)
        self.dropout = nn.Dropout(cfg.dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dropout(self.proj(F.gelu(self.fc(x))))


class Block(nn.Module):
    """Pre-norm transformer encoder block."""

    def __init__(self, cfg: ConditionNetConfig):
        super().__init__()
        self.ln_1 = nn.LayerNorm(cfg.width)
        self.attn = SelfAttention(cfg)
        self.ln_2 = nn.LayerNorm(cfg.width)
        self.mlp = MLP(cfg)

    def forward(self, x: torch.Tensor, first_token_only: bool = False, qkv: torch.Tensor | None = None) -> torch.Tensor:
        a = self.attn(None if qkv is not None else self.ln_1(x), first_token_only, qkv)
        x = (x[:, :1] if first_token_only else x) + a
        return x + self.mlp(self.ln_2(x))

    def forward_prefixed(self, prefix: torch.Tensor, shared: torch.Tensor) -> torch.Tensor:
        """This block over the N*A sequences [prefix[n, a], shared[n, 0], ...]: (N*A, 1+L, W).

        prefix (N, A, W), shared (N, L, W). The norm and q/k/v act token by token and the shared tokens'
        attention over each other is the same for every action, so both run once per frame
        (`SelfAttention.forward_prefixed`); the residual and the MLP run per sequence, as in `forward`.
        """
        n, a, c = prefix.shape
        y_prefix, y_shared = self.attn.forward_prefixed(
            self.attn.qkv(self.ln_1(prefix)), self.attn.qkv(self.ln_1(shared))
        )
        x = torch.cat(
            [(prefix + y_prefix.to(prefix.dtype)).unsqueeze(2), shared.unsqueeze(1) + y_shared.to(shared.dtype)], dim=2
        ).view(n * a, -1, c)
        return x + self.mlp(self.ln_2(x))


class Encoder(nn.Module):
    """A stack of blocks with a final LayerNorm (one "multi-head self-attention transformer" of the paper)."""

    def __init__(self, cfg: ConditionNetConfig, depth: int):
        super().__init__()
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(depth))
        self.ln_f = nn.LayerNorm(cfg.width)

    def forward(
        self, x: torch.Tensor, first_token_only: bool = False, first_qkv: torch.Tensor | None = None
    ) -> torch.Tensor:
        """All output tokens, or with `first_token_only` just token 0 as (N, 1, W).

        Token 0 of the last block depends on every token of the block before, but no other output of the
        last block is needed for it, so the last block computes its query, MLP and norm for token 0 alone.
        `first_qkv`: the first block's q/k/v projections of x, when the caller has them (`forward_prefixed`).
        """
        last = len(self.blocks) - 1
        for i, block in enumerate(self.blocks):
            x = block(x, first_token_only and i == last, first_qkv if i == 0 else None)
        return self.ln_f(x)

    def forward_prefixed(self, prefix: torch.Tensor, shared: torch.Tensor) -> torch.Tensor:
        """Token 0's output (N*A, 1, W) for the N*A sequences [prefix[n, a], shared[n, 0], ...].

        prefix: (N, A, W), one token per (frame, action); shared: (N, L, W), the same L tokens for every
        action of a frame. With several actions and more than one block, the first block computes the
        shared tokens' norm, q/k/v and attention among themselves once per frame (`Block.forward_prefixed`);
        the later blocks are `forward`'s. Otherwise (one action: nothing to share; one block: only token 0
        is needed, whose query is per action anyway; attention dropout in training) the first block's norm
        and q/k/v of the shared tokens are still computed once per frame, and the rest is `forward`.
        """
        n, a = prefix.shape[:2]
        first = self.blocks[0]
        if a > 1 and len(self.blocks) > 1 and not (self.training and first.attn.attn_dropout > 0):
            x = first.forward_prefixed(prefix, shared)
            last = len(self.blocks) - 1
            for i in range(1, last + 1):
                x = self.blocks[i](x, i == last)
            return self.ln_f(x)

        def sequences(p: torch.Tensor, s: torch.Tensor) -> torch.Tensor:  # (N, A, C), (N, L, C) -> (N*A, 1+L, C)
            s = s.unsqueeze(1).expand(-1, a, -1, -1).reshape(n * a, s.shape[1], -1)
            return torch.cat([p.reshape(n * a, 1, -1), s], dim=1)

        def project(t: torch.Tensor) -> torch.Tensor:  # the first block's norm and q/k/v, token by token
            return self.blocks[0].attn.qkv(self.blocks[0].ln_1(t))

        return self.forward(
            sequences(prefix, shared), first_token_only=True, first_qkv=sequences(project(prefix), project(shared))
        )


class ConditionNet(nn.Module):
    """ConditionNET over cached backbone tokens; see the module docstring for the data flow.

    Registry interface (docs/architecture.md, "Model"): `forward(batch) -> {"logits": (B, 2, 3), "aux_losses": {...}}`
    for training triplets and `predict_frames(tokens, text) -> (N, A, 3)` logits for inference.
    """

    config_class = ConditionNetConfig
    feature_kind = "dinov2_tokens"  # what the trainer must feed: cached backbone tokens (N, 257, 384)
    supports_text_contrast = True  # forward reads batch["contrast_text"] (training's data.text_contrast)

    def __init__(self, config: ConditionNetConfig):
        super().__init__()
        self.config = cfg = config
        w = cfg.width
        # Identity at the paper's setting (backbone width == model width): no extra parameters.
        self.input_proj = nn.Identity() if cfg.token_dim == w else nn.Linear(cfg.token_dim, w)
        self.register_buffer("pos_embed", sinusoidal_positions(cfg.num_patches + 1, w), persistent=False)
        self.input_dropout = nn.Dropout(cfg.dropout)
        if cfg.use_state_transformer:
            self.cls_token = nn.Parameter(torch.randn(1, 1, w))  # N(0, 1), as the paper specifies
            self.state_transformer = Encoder(cfg, cfg.state_depth)
        self.text_proj = nn.Linear(cfg.text_dim, w)
        if cfg.use_condition_transformer:
            depth = cfg.condition_depth if cfg.use_state_transformer else cfg.state_depth + cfg.condition_depth
            self.condition_transformer = Encoder(cfg, depth)
            head_in = w
        else:
            head_in = 2 * w  # [cls^, s]: the only way the action reaches the classifier without stage two
        self.head = nn.Sequential(
            nn.Linear(head_in, cfg.head_hidden),
            nn.GELU(),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.head_hidden, cfg.num_classes),
        )
        if cfg.consistency_enabled:
            # CLIP's parameterisation: learn log(1/tau), clamp 1/tau at max_logit_scale.
            self.logit_scale = nn.Parameter(torch.tensor(math.log(1.0 / cfg.init_temperature)))
        self.apply(self._init_weights)

    @staticmethod
    def _init_weights(module: nn.Module) -> None:
        if isinstance(module, nn.Linear):
            # Xavier (as MAE / DeiT linears): scale-aware, so narrow test models train as readily as width 384.
            nn.init.xavier_uniform_(module.weight)
            if module.bias is not None:
                nn.init.zeros_(module.bias)
        elif isinstance(module, nn.LayerNorm):
            nn.init.ones_(module.weight)
            nn.init.zeros_(module.bias)

    def num_parameters(self, trainable_only: bool = True) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad or not trainable_only)

    # ---- stage one: once per frame -------------------------------------------------------------
    def _patches(self, tokens: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        if tokens.dim() != 3:
            raise ValueError(f"tokens must be (N, tokens, dim), got shape {tuple(tokens.shape)}")
        if cfg.drop_backbone_cls:
            tokens = tokens[:, 1:]
        if tokens.shape[1] != cfg.num_patches or tokens.shape[2] != cfg.token_dim:
            raise ValueError(
                f"expected {cfg.num_patches} patch tokens of width {cfg.token_dim}, got {tuple(tokens.shape[1:])}"
                " (check model.num_patches / model.token_dim against the feature cache)"
            )
        return self.input_proj(tokens.float())

    def encode_state(self, tokens: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor]:
        """Backbone tokens (N, 1+L², D) -> (cls^ (N, W) or None without a State Transformer, f^ (N, L², W))."""
        x = self._patches(tokens)
        pos = self.pos_embed.to(x.dtype)
        if not self.config.use_state_transformer:
            return None, self.input_dropout(x + pos[1:])
        cls = self.cls_token.expand(x.shape[0], -1, -1).to(x.dtype)
        h = self.state_transformer(self.input_dropout(torch.cat([cls, x], dim=1) + pos))
        return h[:, 0], h[:, 1:]

    # ---- stage two: once per (frame, action) -----------------------------------------------------
    def condition(self, state: tuple[torch.Tensor | None, torch.Tensor], text: torch.Tensor) -> torch.Tensor:
        """Logits (N, A, 3) for each frame's state and A actions.

        `text` is (A, text_dim) (the same actions for every frame) or (N, A, text_dim).
        """
        cls, feats = state
        n = feats.shape[0]
        if text.dim() == 2:
            text = text.unsqueeze(0).expand(n, -1, -1)
        if text.dim() != 3 or text.shape[0] != n:
            raise ValueError(f"text must be (A, dim) or ({n}, A, dim), got {tuple(text.shape)}")
        a = text.shape[1]
        s = self.text_proj(text.to(self.text_proj.weight.dtype))  # (N, A, W)
        if not self.config.use_condition_transformer:
            e = torch.cat([cls.unsqueeze(1).expand(-1, a, -1), s], dim=-1)
        else:
            # Only E (the output at the action token) is read, so the last block runs for that token alone.
            e = self.condition_transformer.forward_prefixed(s, feats)[:, 0].view(n, a, -1)
        return self.head(e)

    def predict_frames(self, tokens: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        return self.condition(self.encode_state(tokens), text)

    # ---- training ------------------------------------------------------------------------------
    def forward(self, batch: dict[str, torch.Tensor]) -> dict:
        """Triplet batch -> {"logits": (B, 2, 3) for (I-, I+), "aux_losses": {"consistency": scalar}}.

        batch: tokens_pre / tokens_post (B, 1+L², D), text (B, text_dim) the (paraphrased) action,
        optional text_consistency (B, text_dim) and consistency_mask (B,) bool (successful triplets), and
        optional contrast_text (K, text_dim) with contrast_labels (K,) action indices: sentences drawn from the
        paraphrase bank for the "text_contrast" loss on the text projection (`supervised_contrastive`).
        """
        pre, post, text = batch["tokens_pre"], batch["tokens_post"], batch["text"]
        b = pre.shape[0]
        cls, feats = self.encode_state(torch.cat([pre.float(), post.float()], dim=0))  # one pass over both images
        logits = self.condition((cls, feats), torch.cat([text, text], dim=0).unsqueeze(1))[:, 0]
        out: dict = {"logits": logits.view(2, b, -1).transpose(0, 1), "aux_losses": {}}
        if self.config.consistency_enabled:
            e_a = (cls[b:] - cls[:b]).float()
            s_p = self.text_proj(batch.get("text_consistency", text).to(self.text_proj.weight.dtype)).float()
            mask = batch.get("consistency_mask")
            if mask is None:
                mask = torch.ones(b, dtype=torch.bool, device=pre.device)
            scale = self.logit_scale.clamp(max=math.log(self.config.max_logit_scale)).exp()
            with torch.autocast(e_a.device.type, enabled=False):  # cosines and logsumexp in fp32
                out["aux_losses"]["consistency"] = symmetric_info_nce(e_a, s_p, mask, scale.float())
            out["logit_scale"] = scale.detach()
        if "contrast_text" in batch:
            z = self.text_proj(batch["contrast_text"].to(self.text_proj.weight.dtype))
            with torch.autocast(z.device.type, enabled=False):
                loss = supervised_contrastive(z, batch["contrast_labels"], TEXT_CONTRAST_TEMPERATURE)
            out["aux_losses"]["text_contrast"] = loss
        return out
