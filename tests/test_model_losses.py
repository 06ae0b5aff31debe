"""Losses against hand-computed values, and the success mask of the consistency loss."""

import math

import pytest
import torch

from conditionnet.models.conditionnet.modeling_conditionnet import symmetric_info_nce
from conditionnet.models.losses import IGNORE_INDEX, condition_loss, supervised_contrastive
from conditionnet.training.losses import loss_weights_from_first_batch


def test_info_nce_hand_computed_two_by_two():
    # e and s are unit vectors: S = [[1, 0], [0.6, 0.8]] (rows e_i, columns s_j), tau = 1 (scale 1).
    e = torch.tensor([[1.0, 0.0], [0.6, 0.8]])
    s = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    mask = torch.tensor([True, True])
    # rows:    -log(e^1/(e^1+e^0)) - log(e^0.8/(e^0.6+e^0.8))
    # columns: -log(e^1/(e^1+e^0.6)) - log(e^0.8/(e^0+e^0.8))
    rows = -math.log(math.e / (math.e + 1)) - math.log(math.exp(0.8) / (math.exp(0.6) + math.exp(0.8)))
    cols = -math.log(math.e / (math.e + math.exp(0.6))) - math.log(math.exp(0.8) / (1 + math.exp(0.8)))
    expected = (rows + cols) / 2
    got = symmetric_info_nce(e, s, mask, 1.0)
    assert got.item() == pytest.approx(expected, rel=1e-6)


def test_info_nce_temperature_and_cosine():
    # Scaling e or s must not matter (cosine); the logit scale 1/tau must.
    e = torch.tensor([[2.0, 0.0], [1.2, 1.6]])
    s = torch.tensor([[3.0, 0.0], [0.0, 0.5]])
    mask = torch.tensor([True, True])
    a = symmetric_info_nce(e, s, mask, 1.0)
    b = symmetric_info_nce(e / 2, s * 7, mask, 1.0)
    torch.testing.assert_close(a, b)
    # tau = 0.5: every similarity doubles
    S = torch.tensor([[1.0, 0.0], [0.6, 0.8]]) * 2
    rows = -(S.diag() - torch.logsumexp(S, 1)).sum()
    cols = -(S.diag() - torch.logsumexp(S, 0)).sum()
    assert symmetric_info_nce(e, s, mask, 2.0).item() == pytest.approx(((rows + cols) / 2).item(), rel=1e-6)


def test_info_nce_mask_excludes_failed_triplets():
    torch.manual_seed(0)
    e = torch.randn(4, 8, requires_grad=True)
    s = torch.randn(4, 8)
    mask = torch.tensor([True, False, True, True])
    loss = symmetric_info_nce(e, s, mask, 10.0)
    # Equal to the paper's formula computed by hand on the kept rows (still divided by B = 4).
    keep = mask.nonzero().squeeze(1)
    S = torch.nn.functional.normalize(e[keep], dim=-1) @ torch.nn.functional.normalize(s[keep], dim=-1).T * 10
    manual = (-(S.diag() - torch.logsumexp(S, 1)).sum() - (S.diag() - torch.logsumexp(S, 0)).sum()) / 4
    torch.testing.assert_close(loss, manual)
    # A failed segment's features cannot influence the loss: no gradient reaches it ...
    loss.backward()
    assert torch.count_nonzero(e.grad[1]) == 0
    assert torch.count_nonzero(e.grad[0]) > 0
    # ... and changing them leaves the loss unchanged.
    e2, s2 = e.detach().clone(), s.clone()
    e2[1], s2[1] = torch.randn(8), torch.randn(8)
    torch.testing.assert_close(symmetric_info_nce(e2, s2, mask, 10.0), loss.detach())


def test_info_nce_all_failed_is_zero():
    e, s = torch.randn(3, 4), torch.randn(3, 4)
    assert symmetric_info_nce(e, s, torch.zeros(3, dtype=torch.bool), 5.0).item() == 0.0


def test_condition_loss_hand_computed_and_ignore():
    logits = torch.tensor([[[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])  # one triplet: (I-, I+)
    labels = torch.tensor([[0, 1]])
    l0 = -math.log(math.exp(2) / (math.exp(2) + 2))
    l1 = -math.log(math.e / (math.e + 2))
    assert condition_loss(logits, labels).item() == pytest.approx((l0 + l1) / 2, rel=1e-6)
    only_post = torch.tensor([[IGNORE_INDEX, 1]])
    assert condition_loss(logits, only_post).item() == pytest.approx(l1, rel=1e-6)
    assert condition_loss(logits, torch.full((1, 2), IGNORE_INDEX)).item() == 0.0


def test_loss_weights_normalise_first_batch_to_one():
    w = loss_weights_from_first_batch({"condition": 1.1, "consistency": 4.0})
    assert w == {"condition": pytest.approx(1 / 1.1), "consistency": 0.25}
    assert loss_weights_from_first_batch({"consistency": 0.0}) == {"consistency": 1.0}


def test_supervised_contrastive_hand_computed_three_items():
    # unit vectors a=(1,0), b=(0.6,0.8) of class 0, c=(0,1) of class 1; tau = 1. Anchor c has no positive.
    z = torch.tensor([[1.0, 0.0], [0.6, 0.8], [0.0, 1.0]])
    labels = torch.tensor([0, 0, 1])
    # anchor a: -log(e^0.6 / (e^0.6 + e^0)); anchor b: -log(e^0.6 / (e^0.6 + e^0.8))
    a = -math.log(math.exp(0.6) / (math.exp(0.6) + 1))
    b = -math.log(math.exp(0.6) / (math.exp(0.6) + math.exp(0.8)))
    assert supervised_contrastive(z, labels, 1.0).item() == pytest.approx((a + b) / 2, rel=1e-6)
    # only directions count
    assert supervised_contrastive(z * torch.tensor([[3.0], [0.5], [2.0]]), labels, 1.0).item() == pytest.approx(
        (a + b) / 2, rel=1e-6
    )


def test_supervised_contrastive_prefers_classes_apart_and_is_zero_without_positives():
    torch.manual_seed(0)
    centres = torch.randn(3, 16)
    labels = torch.arange(3).repeat_interleave(4)
    clustered = centres[labels] + 0.05 * torch.randn(12, 16)
    mixed = torch.randn(12, 16)
    assert supervised_contrastive(clustered, labels, 0.1) < supervised_contrastive(mixed, labels, 0.1)
    singles = supervised_contrastive(torch.randn(3, 16, requires_grad=True), torch.arange(3), 0.1)
    assert singles.item() == 0.0 and singles.requires_grad
