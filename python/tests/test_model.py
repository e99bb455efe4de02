"""The networks: the training (sparse) and export (gather) operators agree, folded batch
normalisation is batch normalisation, inference is per frame."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import Character, load_character
from faceret_train.methods.paper.model import (
    Block,
    Decoder,
    GatherOps,
    GraphConv,
    NetShape,
    NodeBatchNorm,
    PaperGraph,
    Retargeter,
    SparseOps,
    frame_major,
    node_major,
)

DEMO = REPO_ROOT / "models" / "demo"


@pytest.fixture(scope="module")
def source() -> Character:
    return load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")


@pytest.fixture(scope="module")
def target() -> Character:
    return load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")


def _ops(ch: Character) -> tuple[SparseOps, GatherOps]:
    return SparseOps(ch.tables), GatherOps.from_tables(ch.tables)


def test_sparse_and_gather_operators_agree_with_their_definitions(source: Character) -> None:
    sp, ga = _ops(source)
    t = source.tables
    torch.manual_seed(0)
    n, k = source.vertex_count, 88
    x = torch.randn(n, 4, 5, dtype=torch.float32)
    z = torch.randn(k, 4, 5)
    # the definitions, straight from the tables (float64)
    idx, w = t.mesh_neighbors.indices, t.mesh_neighbors.weights.astype(np.float64)
    xd = x.double().numpy()
    conv = (xd[idx] * w[:, :, None, None]).sum(axis=1)
    pool = np.zeros((k, 4, 5))
    np.add.at(pool, t.assignment, xd * t.pool_weights.astype(np.float64)[:, None, None])
    unpool = z.double().numpy()[t.assignment]
    pidx, pw = t.pooled_neighbors.indices, t.pooled_neighbors.weights.astype(np.float64)
    pconv = (z.double().numpy()[pidx] * pw[:, :, None, None]).sum(axis=1)
    for ops in (sp, ga):
        np.testing.assert_allclose(ops.mesh_conv(x).numpy(), conv, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(ops.pool(x).numpy(), pool, rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(ops.unpool(z).numpy(), unpool.astype(np.float32))
        np.testing.assert_allclose(ops.pooled_conv(z).numpy(), pconv, rtol=1e-5, atol=1e-5)
    # pooling is the region mean
    ones = torch.ones(n, 1, 1)
    np.testing.assert_allclose(sp.pool(ones).numpy().ravel(), 1.0, rtol=1e-5)


def test_sparse_backward_equals_autograd_of_the_gather_form(source: Character) -> None:
    sp, ga = _ops(source)
    torch.manual_seed(1)
    x = torch.randn(source.vertex_count, 3, 4)
    r = torch.randn(88, 3, 4)
    grads = []
    for ops in (sp, ga):
        xi = x.clone().requires_grad_(True)
        y = ops.pooled_conv(ops.pool(ops.mesh_conv(xi)))
        y = ops.mesh_conv(ops.unpool(y * r))
        (y * y).sum().backward()
        assert xi.grad is not None
        grads.append(xi.grad.numpy())
    np.testing.assert_allclose(grads[0], grads[1], rtol=1e-4, atol=1e-5)


def test_node_batch_norm_is_batch_norm() -> None:
    torch.manual_seed(2)
    x = torch.randn(50, 7, 6) * 3 + 1
    ours, ref = NodeBatchNorm(6), torch.nn.BatchNorm1d(6)
    with torch.no_grad():
        ours.weight.uniform_(0.5, 2)
        ours.bias.normal_()
        ref.weight.copy_(ours.weight)
        ref.bias.copy_(ours.bias)
    for _ in range(3):
        y = ours(x)
        y_ref = ref(x.reshape(-1, 6)).reshape(50, 7, 6)
        np.testing.assert_allclose(y.detach().numpy(), y_ref.detach().numpy(), atol=1e-5)
    np.testing.assert_allclose(ours.running_mean.numpy(), ref.running_mean.numpy(), atol=1e-6)
    np.testing.assert_allclose(ours.running_var.numpy(), ref.running_var.numpy(), rtol=1e-5)
    ours.eval()
    ref.eval()
    np.testing.assert_allclose(
        ours(x).detach().numpy(),
        ref(x.reshape(-1, 6)).reshape(50, 7, 6).detach().numpy(),
        atol=1e-5,
    )


@pytest.mark.parametrize("c_in,c_out", [(3, 16), (16, 8)])
def test_block_batch_norm_matches_the_unfolded_layer(
    source: Character, c_in: int, c_out: int
) -> None:
    """Folded (c_in ≤ c_out) or not, a block is GraphConv → BatchNorm1d → ELU, also in the
    gradients and the running statistics."""
    sp, _ = _ops(source)
    torch.manual_seed(3)
    block = Block(c_in, c_out, "mesh", "elu")
    ref_bn = torch.nn.BatchNorm1d(c_out)
    with torch.no_grad():
        block.norm.weight.uniform_(0.5, 2)  # type: ignore[union-attr]
        block.norm.bias.normal_()  # type: ignore[union-attr]
        ref_bn.load_state_dict(block.norm.state_dict())  # type: ignore[union-attr]
    x = torch.randn(source.vertex_count, 4, c_in)
    xr = x.clone().requires_grad_(True)
    x.requires_grad_(True)
    y = block(x, sp)
    h = block.conv(xr, sp)
    n, b, c = h.shape
    y_ref = torch.nn.functional.elu(ref_bn(h.reshape(n * b, c))).reshape(n, b, c)
    np.testing.assert_allclose(y.detach().numpy(), y_ref.detach().numpy(), atol=1e-4)
    g = torch.randn_like(y)
    (y * g).sum().backward()
    (y_ref * g).sum().backward()
    assert x.grad is not None and xr.grad is not None
    np.testing.assert_allclose(x.grad.numpy(), xr.grad.numpy(), atol=1e-3, rtol=1e-3)
    norm = block.norm
    assert norm is not None
    np.testing.assert_allclose(norm.running_mean.numpy(), ref_bn.running_mean.numpy(), atol=1e-5)
    np.testing.assert_allclose(norm.running_var.numpy(), ref_bn.running_var.numpy(), rtol=1e-4)


def test_decoder_output_on_pooled_nodes_equals_unpooling_first(source: Character) -> None:
    sp, ga = _ops(source)
    torch.manual_seed(4)
    dec = Decoder(NetShape((8,), (16,), 4)).eval()
    z = torch.randn(88, 3, 4)
    with torch.no_grad():
        fast = dec(z, sp)
        h = z
        for layer in dec.pooled:
            h = layer(h, sp)
        slow = GraphConv.forward(dec.out.conv, sp.unpool(h), sp)
        np.testing.assert_allclose(fast.numpy(), slow.numpy(), atol=1e-5)
        np.testing.assert_allclose(dec(z, ga).numpy(), fast.numpy(), atol=1e-5)


def test_inference_is_per_frame_and_takes_zero_frames(source: Character, target: Character) -> None:
    torch.manual_seed(5)
    net = Retargeter(NetShape((8,), (16,), 4))
    for m in net.modules():
        if isinstance(m, NodeBatchNorm):
            m.running_mean.normal_(0, 0.2)
            m.running_var.uniform_(0.5, 1.5)
    na, nb = source.vertex_count, target.vertex_count
    graph = PaperGraph(
        net, torch.zeros(na, 3), torch.ones(na, 3), torch.zeros(nb, 3), torch.ones(nb, 3)
    ).eval()
    ga, gb = GatherOps.from_tables(source.tables), GatherOps.from_tables(target.tables)
    tabs = [
        ga.mesh_idx, ga.mesh_w, ga.assign, ga.pool_w, ga.pooled_idx, ga.pooled_w,
        gb.mesh_idx, gb.mesh_w, gb.assign, gb.pool_w, gb.pooled_idx, gb.pooled_w,
    ]  # fmt: skip
    frames = torch.randn(5, na, 3) * 0.1 + torch.from_numpy(source.mesh.positions)
    with torch.no_grad():
        together, back = graph(frames, torch.zeros(0, nb, 3), *tabs)
        alone, _ = graph(frames[2:3], torch.zeros(0, nb, 3), *tabs)
    assert together.shape == (5, nb, 3) and back.shape == (0, na, 3)
    np.testing.assert_allclose(together[2:3].numpy(), alone.numpy(), atol=1e-5)
    # node-major helpers are inverse
    assert torch.equal(frame_major(node_major(frames)), frames)
