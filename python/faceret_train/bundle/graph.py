"""The bundle's graph as PyTorch builds it (docs/bundle.md), written once: `BundleGraph` takes
the graph's fourteen inputs as `format.INPUT_NAMES` names them — both characters' vertices,
then each character's six table inputs (`format.TABLE_INPUTS`) — and gives its two outputs
(`format.OUTPUT_NAMES`). A method's exported graph is a `BundleGraph` that says only how it
maps one character's frames onto the other, in each direction.

The exporter traces `forward`, so its parameters *are* the ONNX inputs: their names and order
here are the contract the Rust engine reads (the tests hold them equal to `INPUT_NAMES`).
"""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor, nn


class Tables(NamedTuple):
    """One character's six table inputs, in the order and with the names of
    `format.TABLE_INPUTS` (indices int64, weights float32)."""

    mesh_nbr_idx: Tensor
    mesh_nbr_w: Tensor
    assign: Tensor
    pool_w: Tensor
    pooled_nbr_idx: Tensor
    pooled_nbr_w: Tensor


class BundleGraph(nn.Module):
    """Both retargeting directions behind the bundle's inputs and outputs. Subclasses give
    `b_from_a` and `a_from_b`; each direction receives the frames of its source character and
    both characters' tables (the source's, then the target's). Either side may have 0 frames:
    the engine feeds the half it does not want that way."""

    def b_from_a(self, a_vertices: Tensor, a: Tables, b: Tables) -> Tensor:
        """(F, V_B, 3): frames of A (F, V_A, 3) retargeted onto B."""
        raise NotImplementedError

    def a_from_b(self, b_vertices: Tensor, b: Tables, a: Tables) -> Tensor:
        """(F, V_A, 3): frames of B (F, V_B, 3) retargeted onto A."""
        raise NotImplementedError

    def forward(
        self,
        a_vertices: Tensor,
        b_vertices: Tensor,
        a_mesh_nbr_idx: Tensor,
        a_mesh_nbr_w: Tensor,
        a_assign: Tensor,
        a_pool_w: Tensor,
        a_pooled_nbr_idx: Tensor,
        a_pooled_nbr_w: Tensor,
        b_mesh_nbr_idx: Tensor,
        b_mesh_nbr_w: Tensor,
        b_assign: Tensor,
        b_pool_w: Tensor,
        b_pooled_nbr_idx: Tensor,
        b_pooled_nbr_w: Tensor,
    ) -> tuple[Tensor, Tensor]:
        """(b_from_a, a_from_b)."""
        a = Tables(
            a_mesh_nbr_idx, a_mesh_nbr_w, a_assign, a_pool_w, a_pooled_nbr_idx, a_pooled_nbr_w
        )
        b = Tables(
            b_mesh_nbr_idx, b_mesh_nbr_w, b_assign, b_pool_w, b_pooled_nbr_idx, b_pooled_nbr_w
        )
        return self.b_from_a(a_vertices, a, b), self.a_from_b(b_vertices, b, a)
