"""The `anchored` configuration: a shared latent anchored on the 88 landmarks, linear decoders
learned from each character's own frames. Beside `paper`, measured against it.

Why: the paper's latent is free, so nothing but the adversarial term ties A's codes to B's, and
its decoders unpool region averages (blocky, jaggy). Here the shared latent *is* the landmark
motion — the pooled graph's 88 nodes carry the displacement of their landmark from the rest
pose — put into one frame by a similarity fitted between the two characters' rest landmarks.
So E_A and E_B agree by construction and each decoder can be learned on its own character
alone, with no pairs:

- E_c(x) = T_c (x[landmarks] − rest[landmarks]), T_A = I, T_B = the similarity B → A;
- D_c(z) = rest + RBF_c(T_c⁻¹ z) + W_c T_c⁻¹ z: an RBF interpolation (φ(r) = r, affine term)
  through the landmarks (the classical prior: the landmark RBF baseline) plus a linear residual W_c
  fitted by ridge regression on the character's own training frames (L_rec, closed form). The
  RBF passes exactly through the landmarks and so does the residual's target, so
  E_c(D_c(z)) = z: the cycle loss is zero by construction.
- The ridge weight is picked per character on held-out blocks of its training frames
  (consecutive frames, so a near-duplicate neighbour does not make overfitting look good).
- The residual is truncated to its leading singular directions (`rank`, `energy_kept`): a
  blendshape rig's residual has about as many as the rig has shapes, which keeps the bundle
  small (the energy kept is reported).

Retargeting is still D_B(E_A(x)), exported as the same ONNX bundle (docs/bundle.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor
from tqdm import tqdm

from ..bundle.graph import BundleGraph, Tables
from ..checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    CHECKPOINT_VERSION,
    CharacterState,
    Checks,
    check_method_tensors,
    save_checkpoint,
)
from ..core.errors import FaceretError, config_from_json
from ..core.mesh import Mesh
from ..core.region import vertex_components
from ..data import Character, CharacterData, prepare_character
from .align import AlignConfig, Alignment, fit_alignment, narrow_take_warnings, similarity_matrix
from .base import FitJob, FitOptions, FitResult, Method, data_overrides
from .baselines import SurfaceMap, closest_surface_points, rbf_matrix, similarity_fit
from .rig_match import MatchConfig, RigMatch, match_rigs, match_summary

NAME = "anchored"
NORMALISATION = "none (landmark displacements from the rest pose)"
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class AnchoredConfig:
    name: str = NAME
    align: str = "auto"  # auto | rig | similarity | moments | adversarial (align.py)
    match: str = "auto"  # how `rig` pairs the rigs' shapes: auto | names | motion (rig_match.py)
    pairing: str = "soft"  # motion pairs: soft (mixes where they fit clearly better) | one-to-one
    ridge: tuple[float, ...] = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)  # relative to feature power
    rank: int = 96  # most singular directions kept of each residual map
    energy_kept: float = 1.0 - 1e-6  # the fewest directions that keep this share of its energy
    latent_floor: float = 1e-9  # code directions below this share of the largest are dropped
    coefficient_margin: float = 0.25  # codes may leave the training range by this share of it
    displacement_bound: float = 2.0  # × the largest training displacement, never exceeded
    rig_poses: int = 4  # random mixes per morph target added to the decoder's frames (0: none)
    validation_fraction: float = 0.2
    validation_block: int = 30  # frames per held-out block
    frames: int | None = None
    test_fraction: float = 0.2
    std_floor: float = 0.01
    chunk_frames: int = 512
    seed: int = 0

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["ridge"] = list(self.ridge)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> AnchoredConfig:
        return config_from_json(AnchoredConfig, d, "anchored configuration")


@dataclass
class Decoder:
    """D_c in the character's own frame, robust to codes it never saw:

    displacement(z) = clamp_V(rbf @ z + (clamp_c(z @ basis) @ u) @ vt)

    - the RBF through the rest landmarks takes the code as it is (smooth, exact at the
      landmarks);
    - the residual reads only the code's coordinates in the span of the character's own
      training codes (`basis`), each softly held within its training range widened by
      `coefficient_margin` (`lo`, `hi`, `soft`): a direction the character never showed, or
      a coordinate far past what it did, cannot be amplified;
    - every vertex's displacement is softly held below `bound` (2× the largest displacement of
      any vertex in the training frames): it rises linearly to 3/4 of the bound, then
      saturates smoothly (u / (1 + u), never reaching it);
    - vertices of pieces not connected to any landmark (floating brow strips, eye lines) take
      the motion of their closest point on the connected surface (`attached`).
    """

    rbf: NDArray[np.float32]  # (V, 88)
    basis: NDArray[np.float32]  # (264, k) the span of the training codes
    lo: NDArray[np.float32]  # (k,)
    hi: NDArray[np.float32]
    soft: NDArray[np.float32]
    u: NDArray[np.float32]  # (k, r)
    vt: NDArray[np.float32]  # (r, 3V)
    bound: float
    report: dict[str, Any]

    def coefficients(self, x: F64) -> F64:
        c = x @ self.basis.astype(np.float64)
        return soft_clamp_np(c, self.lo, self.hi, self.soft)

    def raw_displacement(self, x: F64) -> F64:
        """(F, 3V) before the vertex bound."""
        prior = rbf_motion(self.rbf.astype(np.float64), x)
        return prior + (self.coefficients(x) @ self.u) @ self.vt

    def displacement(self, x: F64) -> F64:
        """(F, 3V) decoded motion of latent codes `x` (F, 264) in the character's frame."""
        d = self.raw_displacement(x)
        f = d.shape[0]
        return bound_np(d.reshape(f, -1, 3), self.bound).reshape(f, -1)


KNEE = 0.75  # the vertex bound is linear up to this share of it


def saturate(u: Any) -> Any:
    """u / (1 + u) for u ≥ 0: slope 1 at 0, rising towards 1 and never reaching it (only
    elementwise arithmetic, which every backend runs)."""
    return u / (1.0 + u)


def soft_clamp_np(x: F64, lo: NDArray[Any], hi: NDArray[Any], soft: NDArray[Any]) -> F64:
    """x inside [lo, hi]; beyond, it saturates smoothly (C¹) towards lo − soft / hi + soft."""
    lo, hi, soft = (np.asarray(v, np.float64) for v in (lo, hi, soft))
    over = hi + soft * saturate(np.maximum(x - hi, 0.0) / soft)
    under = lo - soft * saturate(np.maximum(lo - x, 0.0) / soft)
    return np.where(x > hi, over, np.where(lo > x, under, x))


def bound_np(d: F64, bound: float) -> F64:
    """Per vertex (last axis xyz): lengths up to KNEE·bound kept, longer ones saturate below
    `bound` (C¹), directions kept."""
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    knee = KNEE * bound
    width = bound - knee
    with np.errstate(divide="ignore", invalid="ignore"):
        limited = knee + width * saturate(np.maximum(n - knee, 0.0) / width)
        factor = np.where(n > knee, limited / n, 1.0)
    return d * factor


def landmark_motion(frames: NDArray[np.float32], ch: Character) -> F64:
    """(F, 264): landmark displacements from the rest pose, (landmark, xyz) flattened."""
    rest = ch.mesh.positions.astype(np.float64)[ch.landmarks]
    d = frames[:, ch.landmarks].astype(np.float64) - rest[None]
    return d.reshape(frames.shape[0], -1)


def rbf_weights(ch: Character) -> F64:
    """(V, 88): the RBF through the rest landmarks, evaluated at every rest vertex."""
    rest = ch.mesh.positions.astype(np.float64)
    return rbf_matrix(rest[ch.landmarks], rest)


def rbf_motion(rbf: F64, x: F64) -> F64:
    """(F, 3V): the RBF's interpolation of landmark motions `x` (F, 264), per coordinate."""
    f, (v, k) = x.shape[0], rbf.shape
    # one (3F, 88) @ (88, V) product (BLAS), then back to (F, V, 3)
    zt = x.reshape(f, k, 3).transpose(0, 2, 1).reshape(f * 3, k)
    return (zt @ rbf.T).reshape(f, 3, v).transpose(0, 2, 1).reshape(f, -1)


def _blocks(n: int, cfg: AnchoredConfig) -> NDArray[np.bool_]:
    """Held-out mask over n consecutive frames: whole blocks, seeded."""
    blocks = np.arange(n) // max(cfg.validation_block, 1)
    rng = np.random.default_rng(cfg.seed + 17)
    held = rng.random(int(blocks.max()) + 1) < cfg.validation_fraction
    mask = held[blocks]
    if mask.all() or not mask.any():  # too few frames for blocks: every fifth frame
        mask = np.arange(n) % 5 == 4
    return mask


class _Moments:
    """XᵀX and XᵀY of the ridge problem over chunks of frames (X: the codes, Y: the motion the
    RBF misses), the codes themselves and the largest displacement; memory stays at a few
    (264, 3V) matrices plus (F, 264) codes whatever the frame count."""

    def __init__(self, ch: Character, rbf: F64) -> None:
        self.ch, self.rbf = ch, rbf
        self.rest = ch.mesh.positions.astype(np.float64)
        d = 3 * rbf.shape[1]
        self.xtx = np.zeros((d, d))
        self.xty = np.zeros((d, 3 * rbf.shape[0]))
        self.codes: list[F64] = []
        self.max_motion = 0.0

    def add(self, frames: NDArray[np.float32]) -> None:
        x = landmark_motion(frames, self.ch)
        motion = (frames.astype(np.float64) - self.rest[None]).reshape(frames.shape[0], -1)
        self.xtx += x.T @ x
        self.xty += x.T @ (motion - rbf_motion(self.rbf, x))
        self.codes.append(x)
        if motion.size:
            lengths = np.linalg.norm(motion.reshape(frames.shape[0], -1, 3), axis=2)
            self.max_motion = max(self.max_motion, float(lengths.max()))

    def basis(self, floor: float) -> F64:
        """(264, k): the directions of the codes seen so far above `floor` × the largest."""
        w, v = np.linalg.eigh(self.xtx)
        keep = w > floor * max(float(w.max()), 1e-300)
        return v[:, keep][:, ::-1]

    def solve(self, ridge: float, basis: F64) -> F64:
        """(k, 3V): the residual map from the codes' coordinates in `basis`."""
        ctc = basis.T @ self.xtx @ basis
        k = ctc.shape[0]
        power = max(float(np.trace(ctc)) / max(k, 1), 1e-30)
        return np.linalg.solve(ctc + ridge * power * np.eye(k), basis.T @ self.xty)


def _decode(rbf: F64, basis: F64, w: F64, x: F64) -> F64:
    """The decoded motion of `x` for RBF weights `rbf` and a full residual map `w`."""
    return rbf_motion(rbf, x) + (x @ basis) @ w


def _mean_error(
    ch: Character, frames: NDArray[np.float32], decode: Callable[[F64], F64], chunk: int
) -> float:
    """Mean vertex distance of D_c(E_c(frames)) to frames (the reconstruction error)."""
    rest = ch.mesh.positions.astype(np.float64)
    total, count = 0.0, 0
    for s in range(0, frames.shape[0], chunk):
        f = frames[s : s + chunk]
        pred = rest[None] + decode(landmark_motion(f, ch)).reshape(f.shape[0], -1, 3)
        total += float(np.linalg.norm(pred - f, axis=2).sum())
        count += f.shape[0] * f.shape[1]
    return total / max(count, 1)


def _mean_motion(ch: Character, frames: NDArray[np.float32]) -> float:
    rest = ch.mesh.positions.astype(np.float64)
    return float(np.linalg.norm(frames.astype(np.float64) - rest[None], axis=2).mean())


def code_ranges(
    codes: F64, basis: F64, margin: float
) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    """(lo, hi, soft) of the soft clamp: identity over the training range widened by half the
    margin on each side, saturating within the other half."""
    c = codes @ basis
    lo, hi = c.min(axis=0), c.max(axis=0)
    half = 0.5 * margin * (hi - lo)
    soft = np.maximum(half, 1e-9 * max(float((hi - lo).max(initial=0.0)), 1e-30))
    return (
        (lo - half).astype(np.float32),
        (hi + half).astype(np.float32),
        soft.astype(np.float32),
    )


def floating_attachment(ch: Character) -> tuple[NDArray[np.int64], SurfaceMap | None]:
    """The vertices of pieces that hold no landmark, and each one's closest point on the
    pieces that do (vertices and barycentric weights)."""
    labels = vertex_components(ch.mesh)
    anchored = np.isin(labels, labels[ch.landmarks])
    floating = np.flatnonzero(~anchored)
    if floating.size == 0:
        return floating, None
    tris = ch.mesh.triangles.astype(np.int64)
    surface = tris[anchored[tris].all(axis=1)]
    rest = ch.mesh.positions.astype(np.float64)
    return floating, closest_surface_points(rest[floating], rest, surface)


def attach_floating(ch: Character, rbf: F64, vt: F64) -> tuple[F64, F64, int]:
    """`rbf` (V, 88) and `vt` (r, 3V) with each floating vertex's rows replaced by its closest
    surface point's blend: a piece not connected to the landmarks moves as the surface it
    sits on (a convex blend, so never more)."""
    floating, where = floating_attachment(ch)
    if where is None:
        return rbf, vt, 0
    rbf = rbf.copy()
    vt3 = vt.reshape(vt.shape[0], -1, 3).copy()
    w = where.weights
    rbf[floating] = np.einsum("nk,nkl->nl", w, rbf[where.vertices])
    vt3[:, floating] = np.einsum("nk,rnkc->rnc", w, vt3[:, where.vertices])
    return rbf, vt3.reshape(vt.shape), int(floating.size)


def rig_poses(mesh: Mesh, per_shape: int, seed: int) -> NDArray[np.float32]:
    """Poses of the character's own rig for its decoder: each morph target alone at 1, then
    `per_shape` × (targets) random mixes of two to four targets (weights 0.2–1, seeded); none
    without morph targets or with `per_shape` 0. Performances move shapes together (both eyes
    look the same way, the jaw opens with the lips), so a decoder fitted on them alone cannot
    tell those shapes apart; the rig's own shapes can, and they are the character's own data
    (no pairs with the other character)."""
    m = len(mesh.morph_names)
    if m == 0 or per_shape <= 0:
        return np.zeros((0, mesh.vertex_count, 3), np.float32)
    rng = np.random.default_rng(seed + 101)
    mixes = np.zeros((per_shape * m, m), np.float32)
    for row in mixes:
        picked = rng.choice(m, size=min(m, int(rng.integers(2, 5))), replace=False)
        row[picked] = rng.uniform(0.2, 1.0, picked.size)
    weights = np.concatenate([np.eye(m, dtype=np.float32), mixes])
    return mesh.blend(weights).astype(np.float32)


def fit_decoder(data: CharacterData, cfg: AnchoredConfig) -> Decoder:
    """D_c from the character's own training frames; λ on held-out blocks, reported on the
    8:2 test split."""
    ch, train, chunk = data.character, data.train, cfg.chunk_frames
    rbf = rbf_weights(ch)
    held = _blocks(train.shape[0], cfg)
    fit_part, held_part = train[~held], train[held]
    moments = _Moments(ch, rbf)
    poses = rig_poses(ch.mesh, cfg.rig_poses, cfg.seed)
    for part in (fit_part, poses):
        for s in range(0, part.shape[0], chunk):
            moments.add(part[s : s + chunk])
    scores: dict[float, float] = {}
    if held_part.shape[0]:
        basis = moments.basis(cfg.latent_floor)
        for lam in cfg.ridge:
            w = moments.solve(lam, basis)
            scores[lam] = _mean_error(ch, held_part, partial(_decode, rbf, basis, w), chunk)
        best = min(scores, key=lambda k: scores[k])
    else:  # too few frames to hold any out: the strongest ridge, which leans on the RBF prior
        best = max(cfg.ridge)
    for s in range(0, held_part.shape[0], chunk):  # refit on every training frame
        moments.add(held_part[s : s + chunk])
    basis = moments.basis(cfg.latent_floor)
    u, sv, vt = np.linalg.svd(moments.solve(best, basis), full_matrices=False)
    energy = np.cumsum(sv**2) / max(float((sv**2).sum()), 1e-30)
    r = max(1, min(cfg.rank, int(np.searchsorted(energy, cfg.energy_kept)) + 1, sv.size))
    kept = float((sv[:r] ** 2).sum() / max((sv**2).sum(), 1e-30))
    rbf, vt_r, floating = attach_floating(ch, rbf, vt[:r])
    codes = np.concatenate(moments.codes) if moments.codes else np.zeros((0, basis.shape[0]))
    lo, hi, soft = code_ranges(codes, basis, cfg.coefficient_margin)
    bound = cfg.displacement_bound * max(moments.max_motion, 1e-12)
    dec = Decoder(
        rbf=rbf.astype(np.float32),
        basis=basis.astype(np.float32),
        lo=lo,
        hi=hi,
        soft=soft,
        u=(u[:, :r] * sv[:r]).astype(np.float32),
        vt=vt_r.astype(np.float32),
        bound=float(bound),
        report={},
    )
    test = data.test
    motion = max(_mean_motion(ch, test), 1e-12)
    test_err = _mean_error(ch, test, dec.displacement, chunk)
    prior_err = _mean_error(ch, test, partial(rbf_motion, rbf), chunk)
    dec.report = {
        "ridge": best,
        "validation_error": {f"{k:g}": v for k, v in scores.items()},
        "code_dims": int(basis.shape[1]),
        "rank": r,
        "energy_kept": kept,
        "floating_vertices": floating,
        "rig_poses": int(poses.shape[0]),
        "max_training_motion": moments.max_motion,
        "displacement_bound": float(bound),
        "test_rec_error": test_err,
        "test_rec_relative": test_err / motion,
        "prior_only_test_relative": prior_err / motion,
    }
    return dec


def frame_between(a: Character, b: Character) -> tuple[float, F64]:
    """(s, R): s R maps displacements in A's frame to B's (similarity of the rest landmarks)."""
    pa = a.mesh.positions.astype(np.float64)[a.landmarks]
    pb = b.mesh.positions.astype(np.float64)[b.landmarks]
    s, r, _ = similarity_fit(pa, pb)
    return s, r


def soft_clamp(x: Tensor, lo: Tensor, hi: Tensor, soft: Tensor) -> Tensor:
    """`soft_clamp_np` in torch (exported as Greater, Where and elementwise arithmetic)."""
    over = hi + soft * saturate(torch.relu(x - hi) / soft)
    under = lo - soft * saturate(torch.relu(lo - x) / soft)
    return torch.where(x > hi, over, torch.where(torch.gt(lo, x), under, x))


def bound_lengths(d: Tensor, bound: float) -> Tensor:
    """`bound_np` in torch on (F, V, 3)."""
    n = torch.sqrt((d * d).sum(dim=2, keepdim=True))
    knee = KNEE * bound
    width = bound - knee
    limited = knee + width * saturate(torch.relu(n - knee) / width)
    return d * torch.where(n > knee, limited / n, torch.ones_like(n))


class AnchoredGraph(BundleGraph):
    """The exported graph of docs/bundle.md for the anchored configuration: gather the
    landmarks, subtract their rest positions, map the code into the other character's latent
    (T_AB or T_BA, 264 × 264), then its decoder (the RBF, the clamped low-rank residual, the
    vertex bound). The table inputs are part of the bundle's interface (BundleGraph); this
    configuration reads none of them."""

    def __init__(self, state: dict[str, Any]) -> None:
        super().__init__()
        self.bounds: dict[str, float] = {}
        for c in ("a", "b"):
            for key in ("landmarks", "rest", "basis", "lo", "hi", "soft", "u", "vt"):
                t = state[f"{c}_{key}"]
                self.register_buffer(f"{c}_{key}", t.long() if key == "landmarks" else t.float())
            self.register_buffer(f"{c}_rbf_t", state[f"{c}_rbf"].float().T.contiguous())
            self.bounds[c] = float(state[f"{c}_bound"])
        # row-vector form: z_other = z @ t
        self.register_buffer("a_to_b", state["a_to_b"].float().T.contiguous())
        self.register_buffer("b_to_a", state["b_to_a"].float().T.contiguous())

    def code(self, x: Tensor, src: str, turn: Tensor) -> Tensor:
        """(F, 264): frames `x` of `src` as codes in the other character's latent."""
        # only 2-D matrix products: they take any frame count, 0 included, in every runtime
        f = x.shape[0]
        lm: Tensor = getattr(self, f"{src}_landmarks")
        rest_in: Tensor = getattr(self, f"{src}_rest")
        z = x.index_select(1, lm) - rest_in.index_select(0, lm)  # (F, 88, 3)
        return z.reshape(f, lm.shape[0] * 3) @ turn

    def motion(self, z: Tensor, dst: str) -> Tensor:
        """(F, V, 3): `dst`'s decoder on codes `z`, before the vertex bound."""
        f = z.shape[0]
        rbf_t: Tensor = getattr(self, f"{dst}_rbf_t")  # (88, V)
        k, v = rbf_t.shape
        zt = z.reshape(f, k, 3).transpose(1, 2).reshape(f * 3, k)
        prior = (zt @ rbf_t).reshape(f, 3, v).transpose(1, 2)
        c = soft_clamp(
            z @ getattr(self, f"{dst}_basis"),
            getattr(self, f"{dst}_lo"),
            getattr(self, f"{dst}_hi"),
            getattr(self, f"{dst}_soft"),
        )
        residual = (c @ getattr(self, f"{dst}_u")) @ getattr(self, f"{dst}_vt")
        return prior + residual.reshape(f, v, 3)

    def _map(self, x: Tensor, src: str, dst: str, turn: Tensor) -> Tensor:
        motion = bound_lengths(self.motion(self.code(x, src, turn), dst), self.bounds[dst])
        return getattr(self, f"{dst}_rest") + motion

    def b_from_a(self, a_vertices: Tensor, a: Tables, b: Tables) -> Tensor:
        return self._map(a_vertices, "a", "b", self.a_to_b)

    def a_from_b(self, b_vertices: Tensor, b: Tables, a: Tables) -> Tensor:
        return self._map(b_vertices, "b", "a", self.b_to_a)


def _tensor(a: NDArray[Any]) -> Tensor:
    return torch.from_numpy(np.ascontiguousarray(a))


def decoder_tensors(key: str, ch: Character, dec: Decoder) -> dict[str, Any]:
    """Character `key`'s closed-form decoder as checkpoint entries: its landmarks and rest
    positions, the decoder's tensors (`TENSORS`) and its vertex bound (what AnchoredGraph
    reads)."""
    out: dict[str, Any] = {
        f"{key}_landmarks": _tensor(ch.landmarks.astype(np.int64)),
        f"{key}_rest": _tensor(ch.mesh.positions.astype(np.float32)),
    }
    for name in TENSORS:
        out[f"{key}_{name}"] = _tensor(getattr(dec, name))
    out[f"{key}_bound"] = dec.bound
    return out


def mapped_codes(frames: NDArray[np.float32], ch: Character, t: F64) -> F64:
    """(F, 264): the codes of `frames` of `ch`, mapped by `t` into the other character."""
    return landmark_motion(frames, ch) @ t.T


def cycle_error(
    a: Character, b: Character, dec_b: Decoder, t_ab: F64, frames: NDArray[np.float32]
) -> float:
    """Mean landmark distance |E_B(D_B(E_A(x))) − E_A(x)| (in B's frame) over `frames`."""
    z = mapped_codes(frames, a, t_ab)
    disp = dec_b.displacement(z).reshape(frames.shape[0], -1, 3)
    back = disp[:, b.landmarks]
    return float(np.linalg.norm(back - z.reshape(back.shape), axis=2).mean())


def amplification(
    src: Character, frames: NDArray[np.float32], t: F64, dec: Decoder, chunk: int
) -> dict[str, float]:
    """How far `src`'s training frames, mapped and decoded before the vertex bound, move the
    other character's vertices, relative to that character's own largest training motion."""
    worst = 0.0
    for s in range(0, frames.shape[0], chunk):
        d = dec.raw_displacement(mapped_codes(frames[s : s + chunk], src, t))
        if d.size:
            worst = max(worst, float(np.linalg.norm(d.reshape(d.shape[0], -1, 3), axis=2).max()))
    own = max(float(dec.report["max_training_motion"]), 1e-30)
    return {"max_motion": worst, "ratio": worst / own}


def rig_pairs(
    a: Character, b: Character, turn_ab: F64, align: str, match: MatchConfig
) -> RigMatch | None:
    """The two rigs' shape pairs, or None when a character has no morph targets (or the
    alignment asked for does not use them)."""
    if align not in ("auto", "rig"):
        return None
    if not a.mesh.morph_names or not b.mesh.morph_names:
        return None
    return match_rigs(a, b, turn_ab, match)


def align_characters(
    a: Character,
    b: Character,
    data_a: CharacterData,
    data_b: CharacterData,
    align: AlignConfig,
    match: MatchConfig,
    progress: bool = False,
) -> tuple[Alignment, float]:
    """T_AB and T_BA by `align` (`auto`: through the rigs when both characters have them,
    paired by `match`), and the scale of the similarity from A's frame to B's."""
    s, r = frame_between(a, b)
    k = a.landmarks.size
    turn_ab, turn_ba = similarity_matrix(s, r, k), similarity_matrix(1.0 / s, r.T, k)
    alignment = fit_alignment(
        landmark_motion(data_a.train, a),
        landmark_motion(data_b.train, b),
        turn_ab,
        turn_ba,
        align,
        progress=progress,
        match=rig_pairs(a, b, turn_ab, align.method, match),
    )
    return alignment, s


def fit_anchored(
    *,
    source: Character,
    source_anims: list[str | Path],
    target: Character,
    target_anims: list[str | Path],
    out_dir: str | Path,
    config: AnchoredConfig,
    progress: bool = True,
    warn: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Fit both decoders and the latent alignment, write OUT/checkpoint.pt; returns its state
    (the training summary under "summary"). `warn` receives warnings (amplifying decoders)."""
    out = Path(out_dir)
    started = time.perf_counter()
    bar = tqdm(total=5, desc="anchored fit", disable=not progress)
    datas = []
    for ch, anims, seed in ((source, source_anims, 0), (target, target_anims, 1)):
        datas.append(
            prepare_character(
                ch,
                list(anims),
                frame_count=config.frames,
                test_fraction=config.test_fraction,
                std_floor_rel=config.std_floor,
                seed=config.seed + seed,
            )
        )
        bar.update()
    decoders = []
    for d in datas:
        decoders.append(fit_decoder(d, config))
        bar.update()
    data_a, data_b = datas
    dec_a, dec_b = decoders
    alignment, scale = align_characters(
        source,
        target,
        data_a,
        data_b,
        AlignConfig(method=config.align, seed=config.seed),
        MatchConfig(mode=config.match, pairing=config.pairing),
        progress,
    )
    bar.update()
    bar.close()
    a_to_b, b_to_a = alignment.a_to_b, alignment.b_to_a
    for message in narrow_take_warnings(alignment.report, AlignConfig().max_scale):
        if warn is not None:
            warn(message)
    amp = {
        "a_to_b": amplification(source, data_a.train, a_to_b, dec_b, config.chunk_frames),
        "b_to_a": amplification(target, data_b.train, b_to_a, dec_a, config.chunk_frames),
    }
    for (src, dst), a_ in zip((("A", "B"), ("B", "A")), amp.values(), strict=True):
        if a_["ratio"] > config.displacement_bound and warn is not None:
            warn(
                f"{src} → {dst}: the decoder amplifies: {src}'s training frames would move "
                f"{dst}'s vertices up to {a_['ratio']:.1f}× {dst}'s own largest training "
                f"motion; the bundle holds every vertex below {config.displacement_bound:g}× "
                "(check the landmarks and the training animations)"
            )
    summary = {
        "fit_seconds": round(time.perf_counter() - started, 3),
        "a_to_b_scale": scale,
        "alignment": alignment.report,
        "amplification": amp,
        "a": dec_a.report,
        "b": dec_b.report,
        "cycle_error_a": cycle_error(source, target, dec_b, a_to_b, data_a.test),
        "cycle_error_b": cycle_error(target, source, dec_a, b_to_a, data_b.test),
    }
    state: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "kind": NAME,
        "config": config.to_json(),
        "iteration": 0,
        "a": CharacterState.of(data_a).to_json(),
        "b": CharacterState.of(data_b).to_json(),
        "a_to_b": _tensor(a_to_b),
        "b_to_a": _tensor(b_to_a),
        "summary": summary,
    }
    for key, ch, dec in (("a", source, dec_a), ("b", target, dec_b)):
        state.update(decoder_tensors(key, ch, dec))
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out / CHECKPOINT_NAME, state)
    return state


# --------------------------------------------------------------------------- the method

# the fitted tensors (and their ranks) of each character a checkpoint holds
TENSORS = {"rbf": 2, "basis": 2, "lo": 1, "hi": 1, "soft": 1, "u": 2, "vt": 2}


def configure(options: FitOptions) -> AnchoredConfig:
    if options.resume or options.iterations or options.checkpoint_every:
        raise FaceretError(
            "--config anchored is fitted in closed form: no --iterations/--resume/"
            "--checkpoint-every"
        )
    if options.world_size > 1:
        raise FaceretError("--config anchored is fitted in closed form: run it without torchrun")
    overrides = data_overrides(options)
    for key in ("align", "match", "pairing"):
        if getattr(options, key):
            overrides[key] = getattr(options, key)
    return replace(AnchoredConfig(), **overrides)


def fit_job(job: FitJob, config: AnchoredConfig) -> FitResult:
    state = fit_anchored(**job.inputs(), config=config, warn=job.warn)
    return FitResult(state, summary_lines(state["summary"], job.out_dir))


def summary_lines(s: dict[str, Any], out_dir: Path) -> list[str]:
    """What `fit` says of an anchored fit: each decoder, the alignment, the time."""
    lines = []
    for key in ("a", "b"):
        r = s[key]
        lines.append(
            f"{key.upper()}: ridge {r['ridge']:g}, rank {r['rank']}, test reconstruction "
            f"{r['test_rec_relative']:.3f} of the mean motion (RBF prior alone "
            f"{r['prior_only_test_relative']:.3f})"
            + (f", {r['floating_vertices']} floating vertices" if r["floating_vertices"] else "")
        )
    lines += alignment_lines(s["alignment"])
    lines.append(f"{out_dir}: fitted in {s['fit_seconds']:.1f} s")
    return lines


def alignment_lines(report: dict[str, Any]) -> list[str]:
    """What `fit` says of the alignment: which one, why, and the rig match it used."""
    lines = [f"alignment: {report['method']} ({report.get('why', 'asked for')})"]
    rig = report.get("rig")
    if rig:
        lines.append(match_summary(rig["match"]))
    return lines


def check_state(state: dict[str, Any], checks: Checks) -> None:
    check_method_tensors(state, checks, TENSORS)


METHOD = Method(
    name=NAME,
    configure=configure,
    fit=fit_job,
    graph=AnchoredGraph,
    normalisation=NORMALISATION,
    check_state=check_state,
)
