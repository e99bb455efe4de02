"""The networks of the paper (§III): graph-convolution autoencoders with landmark pooling and
their discriminators.

Tensors inside the networks are node-major, `(nodes, batch, channels)`: a graph operator then
acts on a contiguous `(nodes, batch × channels)` matrix. Every operator comes in two
implementations with the same mathematics:

- `SparseOps` (training): precomputed sparse matrices with their transposes, so the backward
  pass is another sparse product (no scatter);
- `GatherOps` (export): the mesh tables as tensors, the forms of docs/bundle.md. A graph
  convolution is `Σ_slot w[i, slot] · (X W)[idx[i, slot]]` (gathers), pooling Z = DegreeNorm(P X)
  is a product with the region one-hot matrix scaled by `pool_weights`, unpooling Pᵀ Z a gather
  by `assignment`. The tables are graph inputs, not constants.

A `GraphConv` is Kipf & Welling's Â X W + b, Â = D̃^-1/2 (A + I) D̃^-1/2 from the tables; it
applies Â on the narrower side of W (Â (X W) = (Â X) W), which matters at the mesh level.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from torch import Tensor, nn

from ...bundle.format import TABLE_INPUTS, table_inputs
from ...bundle.graph import BundleGraph, Tables
from ...core.tables import NeighborTable, PoolingTables

LANDMARKS = 88


class GraphOps(Protocol):
    """The graph operators of one character, on node-major `(nodes, batch, channels)`."""

    def mesh_conv(self, x: Tensor) -> Tensor: ...

    def pooled_conv(self, x: Tensor) -> Tensor: ...

    def pool(self, x: Tensor) -> Tensor: ...

    def unpool(self, z: Tensor) -> Tensor: ...


class _SparseMap(torch.autograd.Function):
    """y = M x for a constant sparse M; the gradient is Mᵀ g with a precomputed Mᵀ."""

    @staticmethod
    def forward(ctx, x: Tensor, m: Tensor, mt: Tensor) -> Tensor:  # type: ignore[override]
        ctx.mt = mt
        return m @ x

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor, None, None]:  # type: ignore[override]
        return ctx.mt @ g.contiguous(), None, None


class _Pool(torch.autograd.Function):
    """z = P x (region means, a sparse product); the gradient Pᵀ g gives each vertex its
    region's gradient times its pool weight: a gather, cheaper than a sparse product."""

    @staticmethod
    def forward(  # type: ignore[override]
        ctx, x: Tensor, p: Tensor, assign: Tensor, weights: Tensor
    ) -> Tensor:
        ctx.assign, ctx.weights = assign, weights
        return p @ x

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor, None, None, None]:  # type: ignore[override]
        return g.index_select(0, ctx.assign) * ctx.weights, None, None, None


class _Unpool(torch.autograd.Function):
    """y = z[assignment] (a gather); the gradient is the region sum, Uᵀ g as a sparse product."""

    @staticmethod
    def forward(ctx, z: Tensor, assign: Tensor, ut: Tensor) -> Tensor:  # type: ignore[override]
        ctx.ut = ut
        return z.index_select(0, assign)

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor, None, None]:  # type: ignore[override]
        return ctx.ut @ g.contiguous(), None, None


def _csr(rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple[int, int]) -> Tensor:
    coo = torch.sparse_coo_tensor(
        torch.from_numpy(np.stack([rows, cols]).astype(np.int64)),
        torch.from_numpy(vals.astype(np.float32)),
        shape,
        check_invariants=False,
    ).coalesce()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "sparse CSR support is in beta"
        return coo.to_sparse_csr()


def _table_matrix(table: NeighborTable) -> tuple[Tensor, Tensor]:
    """The table's operator as a sparse (N, N) matrix and its transpose (padding dropped)."""
    n, w = table.indices.shape
    rows = np.repeat(np.arange(n), w)
    cols = table.indices.reshape(-1)
    vals = table.weights.reshape(-1)
    keep = vals != 0
    m = _csr(rows[keep], cols[keep], vals[keep], (n, n))
    mt = _csr(cols[keep], rows[keep], vals[keep], (n, n))
    return m, mt


def _apply(x: Tensor, m: Tensor, mt: Tensor, rows: int) -> Tensor:
    n, b, c = x.shape
    y = _SparseMap.apply(x.reshape(n, b * c), m, mt)
    return y.reshape(rows, b, c)


class SparseOps:
    """Training operators from `PoolingTables` (sparse CSR matrices on `device`)."""

    def __init__(self, tables: PoolingTables, device: torch.device | str = "cpu") -> None:
        dev = torch.device(device)
        n = int(tables.assignment.size)
        k = int(tables.region_sizes.size)
        self.nodes, self.regions = n, k
        m, mt = _table_matrix(tables.mesh_neighbors)
        self._mesh = (m.to(dev), mt.to(dev))
        pm, pmt = _table_matrix(tables.pooled_neighbors)
        self._pooled = (pm.to(dev), pmt.to(dev))
        v = np.arange(n)
        a = tables.assignment
        pw = tables.pool_weights
        self._pool = _csr(a, v, pw, (k, n)).to(dev)
        self._assign = torch.from_numpy(a.astype(np.int64)).to(dev)
        self._pool_w = torch.from_numpy(pw.astype(np.float32)).reshape(n, 1).to(dev)
        self._unpool_t = _csr(a, v, np.ones(n, np.float32), (k, n)).to(dev)

    def mesh_conv(self, x: Tensor) -> Tensor:
        return _apply(x, *self._mesh, self.nodes)

    def pooled_conv(self, x: Tensor) -> Tensor:
        return _apply(x, *self._pooled, self.regions)

    def pool(self, x: Tensor) -> Tensor:
        n, b, c = x.shape
        z = _Pool.apply(x.reshape(n, b * c), self._pool, self._assign, self._pool_w)
        return z.reshape(self.regions, b, c)

    def unpool(self, z: Tensor) -> Tensor:
        k, b, c = z.shape
        y = _Unpool.apply(z.reshape(k, b * c), self._assign, self._unpool_t)
        return y.reshape(self.nodes, b, c)


def _gather_conv(x: Tensor, idx: Tensor, w: Tensor) -> Tensor:
    n, width = idx.shape[0], idx.shape[1]
    _, b, c = x.shape
    g = x.index_select(0, idx.reshape(-1)).reshape(n, width, b, c)
    return (g * w.reshape(n, width, 1, 1)).sum(dim=1)


class GatherOps:
    """Export operators: the docs/bundle.md tables as tensors (graph inputs)."""

    def __init__(
        self,
        mesh_idx: Tensor,
        mesh_w: Tensor,
        assign: Tensor,
        pool_w: Tensor,
        pooled_idx: Tensor,
        pooled_w: Tensor,
    ) -> None:
        self.mesh_idx, self.mesh_w = mesh_idx, mesh_w
        self.assign, self.pool_w = assign, pool_w
        self.pooled_idx, self.pooled_w = pooled_idx, pooled_w

    @staticmethod
    def from_tables(tables: PoolingTables, device: torch.device | str = "cpu") -> GatherOps:
        """The six table inputs the bundle feeds (bundle/format.py), as tensors."""
        feeds = table_inputs("x", tables)
        return GatherOps(
            *(torch.from_numpy(feeds[f"x_{name}"]).to(device) for name in TABLE_INPUTS)
        )

    def mesh_conv(self, x: Tensor) -> Tensor:
        return _gather_conv(x, self.mesh_idx, self.mesh_w)

    def pooled_conv(self, x: Tensor) -> Tensor:
        return _gather_conv(x, self.pooled_idx, self.pooled_w)

    def pool(self, x: Tensor) -> Tensor:
        n, b, c = x.shape
        k = self.pooled_idx.shape[0]
        regions = torch.arange(k, device=x.device, dtype=self.assign.dtype)
        onehot = (regions.reshape(k, 1) == self.assign.reshape(1, n)).to(x.dtype)
        p = onehot * self.pool_w.reshape(1, n)
        return (p @ x.reshape(n, b * c)).reshape(k, b, c)

    def unpool(self, z: Tensor) -> Tensor:
        return z.index_select(0, self.assign)


def _activation(name: str) -> nn.Module:
    # in place: every producer of an activation's input here (addmm, addcmul) keeps what its
    # own backward needs, so overwriting its output is safe and saves a pass over memory
    if name == "elu":
        return nn.ELU(inplace=True)
    if name == "relu":
        return nn.ReLU(inplace=True)
    if name == "leaky_relu":
        return nn.LeakyReLU(0.2, inplace=True)
    raise ValueError(f"unknown activation '{name}' (elu, relu, leaky_relu)")


class GraphConv(nn.Module):
    """Â X W + b on the mesh graph (`level="mesh"`) or the pooled graph (`"pooled"`)."""

    def __init__(self, c_in: int, c_out: int, level: str) -> None:
        super().__init__()
        if level not in ("mesh", "pooled"):
            raise ValueError(f"unknown graph level '{level}'")
        self.level = level
        self.weight = nn.Parameter(torch.empty(c_in, c_out))
        self.bias = nn.Parameter(torch.zeros(c_out))
        nn.init.kaiming_uniform_(self.weight.T, a=5**0.5)  # nn.Linear's default
        # Â on the narrower side of W: Â (X W) = (Â X) W
        self.conv_first = c_in <= c_out

    def graph_conv(self, x: Tensor, ops: GraphOps) -> Tensor:
        return ops.mesh_conv(x) if self.level == "mesh" else ops.pooled_conv(x)

    def forward(self, x: Tensor, ops: GraphOps) -> Tensor:
        if self.conv_first:
            y = self.graph_conv(x, ops)
            n, b, _ = y.shape
            return torch.addmm(self.bias, _flat(y), self.weight).reshape(n, b, self.weight.shape[1])
        return self.graph_conv(torch.matmul(x, self.weight), ops) + self.bias

    def forward_unpooled(self, z: Tensor, ops: GraphOps) -> Tensor:
        """The layer applied to `ops.unpool(z)`: since unpooling is a gather, it equals
        Â U (Z W) + b, with W applied on the 88 pooled nodes."""
        return self.graph_conv(ops.unpool(torch.matmul(z, self.weight)), ops) + self.bias


def _flat(x: Tensor) -> Tensor:
    return x.reshape(x.shape[0] * x.shape[1], x.shape[2])


class NodeBatchNorm(nn.Module):
    """Batch normalisation of each channel over all nodes and frames of the batch (what
    `nn.BatchNorm1d` computes on the flattened `(nodes × batch, channels)`, with the same
    running-statistics update). In inference mode it is a per-channel affine map, so each
    frame's result does not depend on the others in the batch."""

    def __init__(self, channels: int, eps: float = 1e-5, momentum: float | None = 0.1) -> None:
        super().__init__()
        self.eps, self.momentum = eps, momentum
        self.track = True  # update the running statistics in training mode
        self._batches = 0  # momentum None: the running statistics average every batch seen
        self.weight = nn.Parameter(torch.ones(channels))
        self.bias = nn.Parameter(torch.zeros(channels))
        self.register_buffer("running_mean", torch.zeros(channels))
        self.register_buffer("running_var", torch.ones(channels))

    def update(self, mean: Tensor, var: Tensor, count: int) -> None:
        if not self.track:
            return
        if self.momentum is None:
            self._batches += 1
            factor = 1.0 / self._batches
        else:
            factor = self.momentum
        with torch.no_grad():
            self.running_mean.lerp_(mean.detach(), factor)
            self.running_var.lerp_(var.detach() * (count / max(count - 1, 1)), factor)

    def reset_statistics(self, momentum: float | None) -> None:
        self.running_mean.zero_()
        self.running_var.fill_(1.0)
        self.momentum, self._batches = momentum, 0

    def scale_shift(self, mean: Tensor, var: Tensor) -> tuple[Tensor, Tensor]:
        """(scale, shift) with BN(h) = h · scale + shift."""
        scale = self.weight * torch.rsqrt(var + self.eps)
        return scale, self.bias - mean * scale

    def forward(self, x: Tensor) -> Tensor:
        if self.training:
            flat = _flat(x)
            var, mean = torch.var_mean(flat, dim=0, correction=0)
            self.update(mean, var, flat.shape[0])
        else:
            mean, var = self.running_mean, self.running_var
        scale, shift = self.scale_shift(mean, var)
        return torch.addcmul(shift, x, scale)


def batch_norms(module: nn.Module) -> list[NodeBatchNorm]:
    return [m for m in module.modules() if isinstance(m, NodeBatchNorm)]


def set_statistics_tracking(module: nn.Module, track: bool) -> None:
    """Whether training-mode forwards of `module` update its running statistics."""
    for m in batch_norms(module):
        m.track = track


class Block(nn.Module):
    """GraphConv, then (hidden layers) batch normalisation and activation.

    When Â comes first (c_in ≤ c_out, e.g. the first mesh layer on 3 coordinates) the batch
    statistics of h = Y W + b (Y = Â X) follow from Y's mean and covariance, so normalisation
    folds into W and b: one matrix product writes the normalised c_out channels. This is
    exactly batch normalisation, computed where the data is narrow."""

    def __init__(self, c_in: int, c_out: int, level: str, act: str | None) -> None:
        super().__init__()
        self.conv = GraphConv(c_in, c_out, level)
        self.norm = NodeBatchNorm(c_out) if act is not None else None
        self.act = _activation(act) if act is not None else None

    def forward(self, x: Tensor, ops: GraphOps) -> Tensor:
        if self.norm is None:
            return self.conv(x, ops)
        assert self.act is not None
        if not self.conv.conv_first:
            return self.act(self.norm(self.conv(x, ops)))
        y = self.conv.graph_conv(x, ops)
        n, b, _ = y.shape
        flat = _flat(y)
        w, bias = self.conv.weight, self.conv.bias
        if self.training:
            mean_y = flat.mean(dim=0)
            centred = flat - mean_y
            cov = (centred.T @ centred) / flat.shape[0]
            mean = mean_y @ w + bias
            var = ((cov @ w) * w).sum(dim=0).clamp_min(0.0)
            self.norm.update(mean, var, flat.shape[0])
        else:
            mean, var = self.norm.running_mean, self.norm.running_var
        scale, shift = self.norm.scale_shift(mean, var)
        h = torch.addmm(bias * scale + shift, flat, w * scale)
        return self.act(h).reshape(n, b, w.shape[1])


@dataclass(frozen=True)
class NetShape:
    """Channel widths: mesh-level layers, pooled-level layers, the latent per landmark node."""

    mesh_channels: tuple[int, ...]
    pooled_channels: tuple[int, ...]
    latent_channels: int
    activation: str = "elu"


class Encoder(nn.Module):
    """(V, B, 3) standardised positions → (88, B, latent): mesh GCs, pooling, pooled GCs."""

    def __init__(self, shape: NetShape, *, last_activation: bool = False) -> None:
        super().__init__()
        act = shape.activation
        widths = [3, *shape.mesh_channels]
        self.mesh = nn.ModuleList(
            Block(a, b, "mesh", act) for a, b in zip(widths[:-1], widths[1:], strict=True)
        )
        pw = [widths[-1], *shape.pooled_channels]
        self.pooled = nn.ModuleList(
            Block(a, b, "pooled", act) for a, b in zip(pw[:-1], pw[1:], strict=True)
        )
        self.out = Block(pw[-1], shape.latent_channels, "pooled", act if last_activation else None)

    def forward(self, x: Tensor, ops: GraphOps) -> Tensor:
        for layer in self.mesh:
            x = layer(x, ops)
        x = ops.pool(x)
        for layer in self.pooled:
            x = layer(x, ops)
        return self.out(x, ops)


class Decoder(nn.Module):
    """(88, B, latent) → (V, B, 3): pooled GCs, unpooling, mesh GCs (the encoder mirrored)."""

    def __init__(self, shape: NetShape) -> None:
        super().__init__()
        act = shape.activation
        pw = [shape.latent_channels, *reversed(shape.pooled_channels), shape.mesh_channels[-1]]
        self.pooled = nn.ModuleList(
            Block(a, b, "pooled", act) for a, b in zip(pw[:-1], pw[1:], strict=True)
        )
        mw = list(reversed(shape.mesh_channels))
        self.mesh = nn.ModuleList(
            Block(a, b, "mesh", act) for a, b in zip(mw[:-1], mw[1:], strict=True)
        )
        self.out = Block(mw[-1], 3, "mesh", None)

    def forward(self, z: Tensor, ops: GraphOps) -> Tensor:
        for layer in self.pooled:
            z = layer(z, ops)
        if not self.mesh:
            return self.out.conv.forward_unpooled(z, ops)
        x = ops.unpool(z)
        for layer in self.mesh:
            x = layer(x, ops)
        return self.out(x, ops)


class Discriminator(nn.Module):
    """An encoder-shaped network, then a linear map of the flattened 88 nodes and a sigmoid."""

    def __init__(self, shape: NetShape) -> None:
        super().__init__()
        self.features = Encoder(shape, last_activation=True)
        self.head = nn.Linear(LANDMARKS * shape.latent_channels, 1)

    def forward(self, x: Tensor, ops: GraphOps) -> Tensor:
        f = self.features(x, ops)  # (88, B, L)
        k, b, c = f.shape
        return torch.sigmoid(self.head(f.permute(1, 0, 2).reshape(b, k * c))).reshape(b)


class Retargeter(nn.Module):
    """The four generator networks (E_A, D_A, E_B, D_B) and the two discriminators."""

    def __init__(self, shape: NetShape) -> None:
        super().__init__()
        self.shape = shape
        self.enc_a, self.dec_a = Encoder(shape), Decoder(shape)
        self.enc_b, self.dec_b = Encoder(shape), Decoder(shape)
        self.disc_a, self.disc_b = Discriminator(shape), Discriminator(shape)

    def generator_parameters(self) -> list[nn.Parameter]:
        mods = [self.enc_a, self.dec_a, self.enc_b, self.dec_b]
        return [p for m in mods for p in m.parameters()]

    def discriminator_parameters(self) -> list[nn.Parameter]:
        return [p for m in (self.disc_a, self.disc_b) for p in m.parameters()]


def node_major(x: Tensor) -> Tensor:
    """(B, V, 3) → (V, B, 3), contiguous."""
    return x.permute(1, 0, 2).contiguous()


def frame_major(x: Tensor) -> Tensor:
    """(V, B, 3) → (B, V, 3), contiguous."""
    return x.permute(1, 0, 2).contiguous()


class PaperGraph(BundleGraph):
    """The exported graph (docs/bundle.md, BundleGraph): raw positions in, each direction
    E_src then D_dst on both characters' tables; standardisation inside, batch norm in
    inference mode."""

    def __init__(
        self,
        net: Retargeter,
        mean_a: Tensor,
        std_a: Tensor,
        mean_b: Tensor,
        std_b: Tensor,
    ) -> None:
        super().__init__()
        self.enc_a, self.dec_a = net.enc_a, net.dec_a
        self.enc_b, self.dec_b = net.enc_b, net.dec_b
        self.register_buffer("mean_a", mean_a.clone())
        self.register_buffer("std_a", std_a.clone())
        self.register_buffer("mean_b", mean_b.clone())
        self.register_buffer("std_b", std_b.clone())

    def b_from_a(self, a_vertices: Tensor, a: Tables, b: Tables) -> Tensor:
        xa = node_major((a_vertices - self.mean_a) / self.std_a)
        y = frame_major(self.dec_b(self.enc_a(xa, GatherOps(*a)), GatherOps(*b)))
        return y * self.std_b + self.mean_b

    def a_from_b(self, b_vertices: Tensor, b: Tables, a: Tables) -> Tensor:
        xb = node_major((b_vertices - self.mean_b) / self.std_b)
        y = frame_major(self.dec_a(self.enc_b(xb, GatherOps(*b)), GatherOps(*a)))
        return y * self.std_a + self.mean_a
