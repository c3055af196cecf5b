"""MapGR model: shapes, GRL gradients reaching every query, gradient weakening, matching."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from mapdata.mapgr.bev import BEVEncoder
from mapdata.mapgr.config import LossConfig, ModelConfig
from mapdata.mapgr.decoder import reference_to_grid
from mapdata.mapgr.grl import weaken_gradient
from mapdata.mapgr.losses import detection_losses, global_loss, mapgr_loss, match_layers
from mapdata.mapgr.matcher import Matches, hungarian_match, ordering_l1
from mapdata.mapgr.model import MapGR, build_model, count_parameters
from mapdata.synthetic.batches import synthetic_batch

MASK_SHAPE = (40, 20)
METRES = (60.0, 30.0)


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """Tiny models run fastest on one thread, above all on a loaded machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def small_config(**changes: object) -> ModelConfig:
    values: dict[str, object] = {
        "num_points": 6,
        "embed_dims": 32,
        "num_queries": 8,
        "num_layers": 3,
        "num_heads": 4,
        "ffn_dims": 64,
        "dropout": 0.0,
        "encoder_channels": 16,
        "grl_hidden": 64,
        "grl_map_size": (10, 5),
        "grl_cnn_channels": 8,
        "grg_pool_size": (5, 3),
        "grg_embed_dims": 16,
    }
    values.update(changes)
    return ModelConfig(**values)  # type: ignore[arg-type]


def make_model(config: ModelConfig, seed: int = 0) -> torch.nn.Module:
    torch.manual_seed(seed)
    return build_model(config, MASK_SHAPE, 3)


def test_output_shapes_per_layer() -> None:
    config = small_config()
    output = make_model(config)(synthetic_batch(batch_size=2))
    assert len(output.class_logits) == len(output.points) == len(output.queries) == 3
    for logits, points, queries in zip(
        output.class_logits, output.points, output.queries, strict=True
    ):
        assert logits.shape == (2, 8, 3)
        assert points.shape == (2, 8, 6, 2)
        assert queries.shape == (2, 8, 6, 32)
        assert bool(((points > 0) & (points < 1)).all())
    assert [m.shape for m in output.map_logits] == [(2, 3, *MASK_SHAPE)] * 2


def test_baseline_has_no_global_modules_and_fewer_parameters() -> None:
    baseline = make_model(small_config(grl=False, grg=False))
    with_grl = make_model(small_config(grg=False))
    full = make_model(small_config())
    assert baseline(synthetic_batch()).map_logits == []
    assert count_parameters(baseline) < count_parameters(with_grl) < count_parameters(full)


def test_grg_needs_grl() -> None:
    with pytest.raises(ValueError, match="grg needs grl"):
        small_config(grl=False, grg=True)


def _layer0(model: torch.nn.Module, batch: dict) -> tuple:
    """The model's output, layer 0's outputs stacked as one layer, and their matches."""
    output = model(batch)
    logits, points = output.class_logits[0][None], output.points[0][None]
    return output, logits, points, match_layers(logits, points, batch, LossConfig())


def _per_query_norm(grad: torch.Tensor) -> torch.Tensor:
    return grad.abs().sum(dim=(2, 3))  # [B, Q]


def test_global_loss_reaches_every_query_point_loss_only_matched() -> None:
    batch = synthetic_batch(batch_size=2)
    model = make_model(small_config())
    output, logits, points, matches = _layer0(model, batch)
    queries = output.queries[0]
    # GRL: the global loss of layer 0 gives every query of layer 0 a gradient.
    (grad_global,) = torch.autograd.grad(global_loss(output.map_logits[0], batch["mask"]), queries)
    assert bool((_per_query_norm(grad_global) > 0).all())
    # The point loss only reaches the matched queries.
    losses = detection_losses(logits, points, batch, matches, LossConfig(), METRES)
    (grad_points,) = torch.autograd.grad(losses["points"].sum(), queries)
    norms = _per_query_norm(grad_points)
    for b in range(2):
        matched = torch.zeros(8, dtype=torch.bool)
        matched[matches.of(0, b)] = True
        assert int(matched.sum()) == b + 1
        assert bool((norms[b, matched] > 0).all())
        assert bool((norms[b, ~matched] == 0).all())


def test_without_grl_unmatched_queries_get_no_gradient_from_detection_points() -> None:
    batch = synthetic_batch(batch_size=2)
    output, logits, points, matches = _layer0(make_model(small_config(grl=False, grg=False)), batch)
    losses = detection_losses(logits, points, batch, matches, LossConfig(), METRES)
    (grad,) = torch.autograd.grad(losses["points"].sum(), output.queries[0])
    norms = _per_query_norm(grad)
    unmatched = torch.ones(2, 8, dtype=torch.bool)
    for b in range(2):
        unmatched[b, matches.of(0, b)] = False
    assert bool((norms[unmatched] == 0).all())
    assert int(unmatched.sum()) == 2 * 8 - 3


def test_gradient_weakening_scales_global_gradient_by_one_minus_c() -> None:
    batch = synthetic_batch(batch_size=2)
    grads = {}
    strong = make_model(small_config(grad_weakening=0.0))
    weak = make_model(small_config(grad_weakening=0.8))
    weak.load_state_dict(strong.state_dict())
    for name, model in (("strong", strong), ("weak", weak)):
        output = model(batch)
        loss = global_loss(output.map_logits[0], batch["mask"])
        (grads[name],) = torch.autograd.grad(loss, output.queries[0])
    # (torch.testing.assert_close costs seconds of lazy imports; allclose says the same.)
    assert bool(grads["strong"].abs().max() > 0)
    assert torch.allclose(grads["weak"], 0.2 * grads["strong"], rtol=1e-4, atol=1e-9)


@settings(max_examples=50, deadline=None)
@given(c=st.floats(0.0, 1.0), values=st.lists(st.floats(-5, 5), min_size=1, max_size=6))
def test_weaken_gradient_keeps_value_scales_gradient(c: float, values: list[float]) -> None:
    x = torch.tensor(values, dtype=torch.float64, requires_grad=True)
    y = weaken_gradient(x, c)
    assert torch.allclose(y.detach(), x.detach(), rtol=1e-12, atol=1e-12)
    y.sum().backward()
    assert torch.allclose(x.grad, torch.full_like(x, 1.0 - c), rtol=1e-12, atol=1e-12)


def test_total_loss_backward_and_layer_weights() -> None:
    batch = synthetic_batch(batch_size=2)
    model = make_model(small_config())
    output = model(batch)
    heavy = LossConfig(grl_layer_detection_weight=1.0)
    light = LossConfig(grl_layer_detection_weight=0.1)
    total_heavy, parts = mapgr_loss(output, batch, heavy, METRES)
    total_light, _ = mapgr_loss(output, batch, light, METRES)
    assert set(parts) >= {"d0.class", "d0.points", "d0.direction", "d0.global", "d1.global"}
    assert "d2.global" not in parts
    detection = [
        2.0 * parts[f"d{i}.class"] + 5.0 * parts[f"d{i}.points"] + 0.005 * parts[f"d{i}.direction"]
        for i in range(3)
    ]
    expected = sum(detection) + parts["d0.global"] + parts["d1.global"]
    assert float(total_heavy.detach()) == pytest.approx(expected, rel=1e-5)
    difference = float((total_heavy - total_light).detach())
    assert difference == pytest.approx(0.9 * (detection[0] + detection[1]), rel=1e-5)
    total_light.backward()
    assert all(p.grad is not None for p in model.parameters())


def test_reference_to_grid_matches_mask_layout() -> None:
    # A BEV with one bright pixel at row 3 (x near the front), column 15 (y towards the right).
    bev = torch.zeros(1, 1, 10, 20)
    bev[0, 0, 3, 15] = 1.0
    # Pixel centre: x_n = 1 - 3.5 / 10, y_n = 1 - 15.5 / 20.
    reference = torch.tensor([[[[1 - 3.5 / 10, 1 - 15.5 / 20]]]])
    sampled = F.grid_sample(bev, reference_to_grid(reference), align_corners=False)
    assert float(sampled) == pytest.approx(1.0)
    corner = reference_to_grid(torch.tensor([1.0, 1.0]))
    assert corner.tolist() == [-1.0, -1.0]  # front-left corner = row 0, column 0


def _match_one(
    logits: torch.Tensor,
    predictions: torch.Tensor,
    gt_classes: torch.Tensor,
    orderings: torch.Tensor,
    valid: torch.Tensor,
) -> Matches:
    """One layer and one sample: logits [Q, C], points [Q, P, 2], GT [N], [N, O, P, 2]."""
    return hungarian_match(
        logits[None, None],
        predictions[None, None],
        gt_classes[None],
        orderings[None],
        valid[None],
        torch.ones(1, gt_classes.numel(), dtype=torch.bool),
        cost_class=2.0,
        cost_points=5.0,
    )


def test_hungarian_match_uses_best_ordering_and_ignores_padding() -> None:
    line = torch.tensor([[0.1, 0.1], [0.2, 0.2], [0.3, 0.3]])
    orderings = torch.stack([line, line.flip(0), torch.full_like(line, 0.9)])[None]  # [1, 3, 3, 2]
    valid = torch.tensor([[True, True, False]])
    predictions = torch.stack([torch.full_like(line, 0.9), line.flip(0)])  # pred 0 = padded one
    match = _match_one(torch.zeros(2, 3), predictions, torch.tensor([1]), orderings, valid)
    assert match.query.tolist() == [1]
    assert match.instance.tolist() == [0]
    assert match.ordering.tolist() == [1]
    cost = ordering_l1(predictions[None], orderings[None], valid[None])[0]
    assert float(cost[1, 0, 1]) == 0.0
    assert float(cost[1, 0, 0]) == pytest.approx(2 * (0.2 + 0.0 + 0.2))  # summed L1
    assert float(cost[0, 0, 2]) >= 1e8


def test_hungarian_match_prefers_the_right_class() -> None:
    line = torch.tensor([[0.5, 0.1], [0.5, 0.9]])
    orderings = torch.stack([line, line.flip(0)])[None]
    valid = torch.ones(1, 2, dtype=torch.bool)
    predictions = torch.stack([line, line])
    logits = torch.tensor([[5.0, -5.0, -5.0], [-5.0, -5.0, 5.0]])  # query 1 says "boundary"
    match = _match_one(logits, predictions, torch.tensor([2]), orderings, valid)
    assert match.query.tolist() == [1]


def _reference_match(
    logits: torch.Tensor, points: torch.Tensor, batch: dict, config: LossConfig
) -> list[tuple[list[int], list[int], list[int]]]:
    """One layer, one sample at a time, straight from the definition (valid GT only)."""
    out = []
    for b in range(logits.shape[0]):
        valid = batch["instance_valid"][b]
        gt_classes = batch["classes"][b][valid]
        orderings = batch["orderings"][b][valid][..., :2]
        ordering_valid = batch["ordering_valid"][b][valid]
        prob = logits[b].sigmoid()
        neg = 0.75 * prob.pow(2) * -(1 - prob + 1e-8).log()
        pos = 0.25 * (1 - prob).pow(2) * -(prob + 1e-8).log()
        class_cost = pos[:, gt_classes] - neg[:, gt_classes]
        diff = (points[b][:, None, None] - orderings[None]).abs().sum(dim=(-1, -2))
        diff = diff.masked_fill(~ordering_valid[None], 1e8)
        point_cost, best = diff.min(-1)
        cost = config.cost_class * class_cost + config.cost_points * point_cost
        rows, cols = linear_sum_assignment(cost.numpy())
        instances = valid.nonzero().flatten()
        out.append((rows.tolist(), instances[cols].tolist(), best[rows, cols].tolist()))
    return out


def test_batched_matching_of_all_layers_equals_one_by_one() -> None:
    batch = synthetic_batch(batch_size=3, max_instances=3)
    output = make_model(small_config())(batch)
    logits, points = torch.stack(output.class_logits).detach(), torch.stack(output.points).detach()
    matches = match_layers(logits, points, batch, LossConfig())
    assert matches.per_layer == (6, 6, 6)  # samples hold 1, 2 and 3 instances
    for layer in range(3):
        expected = _reference_match(logits[layer], points[layer], batch, LossConfig())
        for b, (queries, instances, orderings) in enumerate(expected):
            keep = (matches.layer == layer) & (matches.sample == b)
            order = matches.query[keep].argsort()
            assert matches.query[keep][order].tolist() == sorted(queries)
            by_query = dict(zip(queries, zip(instances, orderings, strict=True), strict=True))
            got = zip(
                matches.query[keep][order].tolist(),
                matches.instance[keep][order].tolist(),
                matches.ordering[keep][order].tolist(),
                strict=True,
            )
            assert {q: (n, o) for q, n, o in got} == by_query


def test_grl_without_grg_is_skipped_at_inference() -> None:
    batch = synthetic_batch()
    grl_only = make_model(small_config(grg=False))
    assert len(grl_only(batch).map_logits) == 2
    grl_only.eval()
    assert grl_only(batch).map_logits == []
    full = make_model(small_config()).eval()
    assert len(full(batch).map_logits) == 2  # GRG reads the map, so GRL runs


class _ImageStubEncoder(BEVEncoder):
    """Stands in for a camera encoder: BEV features from another batch key entirely."""

    def __init__(self, embed_dims: int, bev_shape: tuple[int, int]) -> None:
        super().__init__()
        self.embed_dims = embed_dims
        self.bev_shape = bev_shape
        self.lift = torch.nn.Linear(4, embed_dims * bev_shape[0] * bev_shape[1])

    def forward(self, batch: Mapping[str, Any]) -> torch.Tensor:
        features = self.lift(batch["image_summary"])
        return features.view(-1, self.embed_dims, *self.bev_shape)


def test_another_bev_encoder_plugs_in_without_touching_the_decoder() -> None:
    config = small_config()
    torch.manual_seed(0)
    model = MapGR(config, _ImageStubEncoder(config.embed_dims, (7, 3)), MASK_SHAPE)
    batch = {**synthetic_batch(batch_size=2), "image_summary": torch.randn(2, 4)}
    del batch["mask"]  # the decoder never reads the mask
    output = model(batch)
    assert output.points[-1].shape == (2, 8, 6, 2)
    output.points[-1].sum().backward()
    assert model.encoder.lift.weight.grad is not None
    with pytest.raises(ValueError, match="channels"):
        MapGR(config, _ImageStubEncoder(16, (7, 3)), MASK_SHAPE)
