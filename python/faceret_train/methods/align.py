"""Latent alignment: the translation T_AB from A's latent codes to B's, learned from unpaired
frames (issue: "learn the target's own expression style").

The anchored latent of a frame is its 88 landmarks' motion from the rest pose (264 numbers).
A similarity fitted between the two rest landmark sets puts A's codes into B's frame, but it
knows nothing of how B's artist moves B: B may open the jaw wider, smile higher, blink with its
own lids. What is known is how B moves *in its own training frames*, so T_AB is fitted so that
A's training codes, mapped, are distributed like B's — with no pairs. Three ways, each a linear
map (264 × 264, column convention z_B = T z_A), so rest maps to rest and the graph stays a
matrix product:

- `similarity`: T = kron(I₈₈, s R), the turn and scale between the rest landmark sets.
- `moments` (closed form): the similarity, then the smallest rotation taking the span of A's
  turned codes onto the span of B's codes (principal vectors between the two subspaces, up to
  `span_energy` of each one's second moment), then along each of those aligned directions the
  ratio of B's to A's root-mean-square code (clipped to [1/`max_scale`, `max_scale`]); each
  direction of that correction is kept only as far as two independent halves of the training
  frames agree on it (split-half reliability). It matches what an unpaired character reliably
  shows — the span (which shapes it has, in which directions) and each direction's amplitude —
  and nothing finer. Full covariance matching (whitening by A's covariance, colouring by B's)
  was measured worse: two performances differ in how often they use each shape, and matching
  the whole covariance turns that into style (see docs/training.md, `--config anchored`).
- `adversarial`: the paper's loss on the latents: starting from `moments`, T_AB and T_BA are
  trained with least-squares discriminators on B's and A's codes (sigmoid outputs), the cycle
  T_BA(T_AB(z)) ≈ z, and a term holding each map near its closed-form start in place of the
  reconstruction loss; weights 1 / 1 / 0.25, Adam 1e-3 / 1e-4 (TTUR), one discriminator step
  per five. Kept selectable; docs/results.md reports whether it beats `moments`.
- `rig` (both characters have morph targets): T is fitted on the pairs of shapes the two rigs
  share (`rig_match.py`: found by motion or by name), each A shape's code mapped onto its
  partner's, by ridge regression towards a base map (`rig_base`: the similarity; the
  `moments` map there was measured no better — a rig of another vocabulary 0.055 against
  0.054, the real avatar by motion alone 0.094 against 0.089) — so along every direction A's
  rig moves the pairs decide, and elsewhere (a direction no pair covers) the base does.
  Distribution matching only sees how often two takes use each shape; the pairs say which of
  B's motions *is* A's smile.
- `auto` (default): `rig` when both characters have rigs with at least `MIN_RIG_PAIRS` pairs,
  else `moments`; the report says which and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from ..core.errors import FaceretError
from .rig_match import RigMatch

F64 = NDArray[np.float64]
ALIGNMENTS = ("auto", "rig", "similarity", "moments", "adversarial")
MIN_RIG_PAIRS = 4  # fewer shape pairs than this cannot say much: `auto` uses `moments`


@dataclass(frozen=True)
class AlignConfig:
    method: str = "auto"
    span_energy: float = 0.9999  # share of each character's code energy whose span is aligned
    max_scale: float = 2.0  # amplitude ratios are clipped to [1/max_scale, max_scale]
    block: int = 30  # frames per block of the split-half reliability check
    # adversarial refinement (the paper's weights and optimiser settings)
    iterations: int = 3000
    batch_size: int = 32
    lr_generator: float = 1e-3
    lr_discriminator: float = 1e-4
    discriminator_every: int = 5
    w_anchor: float = 1.0
    w_cyc: float = 1.0
    w_adv: float = 0.25
    hidden: int = 128
    seed: int = 0
    # rig: ridge towards the base map (per unit of a shape code's power) and the base
    rig_ridge: float = 1e-3
    rig_base: str = "similarity"  # similarity | moments


@dataclass
class Alignment:
    """T_AB (B's frame from A's raw codes) and T_BA, with what the fit measured."""

    a_to_b: F64  # (264, 264)
    b_to_a: F64
    report: dict[str, Any] = field(default_factory=dict)


def similarity_matrix(scale: float, rotation: F64, landmarks: int) -> F64:
    """kron(I, s R): the same turn of every landmark's displacement (flat (landmark, xyz))."""
    return np.kron(np.eye(landmarks), scale * np.asarray(rotation, np.float64))


def span_basis(codes: F64, energy: float) -> F64:
    """Orthonormal basis (D, k) of the fewest principal directions of `codes` (F, D) about
    the rest pose that hold `energy` of their second moment."""
    _, sv, vt = np.linalg.svd(codes, full_matrices=False)
    power = sv**2
    total = float(power.sum())
    if not total > 0:
        raise FaceretError("alignment: the training frames never move the landmarks")
    k = int(np.searchsorted(np.cumsum(power) / total, energy)) + 1
    return vt[: min(k, vt.shape[0])].T


def principal_rotation(basis_a: F64, basis_b: F64) -> tuple[F64, F64]:
    """(R, directions): the smallest rotation taking span(basis_a) onto span(basis_b) — each
    principal vector of A's span turned in its plane onto its partner in B's, the rest of the
    space left alone — and B's principal vectors (D, k) it lands on."""
    p, _, qt = np.linalg.svd(basis_a.T @ basis_b)
    k = min(basis_a.shape[1], basis_b.shape[1])
    a = (basis_a @ p)[:, :k]
    b = (basis_b @ qt.T)[:, :k]
    d = basis_a.shape[0]
    rot = np.eye(d)
    for i in range(k):
        cos = float(np.clip(a[:, i] @ b[:, i], -1.0, 1.0))
        w = b[:, i] - cos * a[:, i]
        norm = float(np.linalg.norm(w))
        if norm < 1e-12:
            continue
        w /= norm
        sin = float(np.sqrt(max(0.0, 1.0 - cos * cos)))
        ai = a[:, i]
        plane = np.outer(ai, ai) + np.outer(w, w)
        turn = np.eye(d) + (cos - 1.0) * plane + sin * (np.outer(w, ai) - np.outer(ai, w))
        rot = turn @ rot
    return rot, b


def rotate_and_scale(codes_a: F64, codes_b: F64, cfg: AlignConfig) -> tuple[F64, dict[str, Any]]:
    """The principal rotation between the two spans, then each aligned direction scaled by
    the ratio of B's to A's root-mean-square code (`codes_a` already in B's frame)."""
    ba = span_basis(codes_a, cfg.span_energy)
    bb = span_basis(codes_b, cfg.span_energy)
    rot, dirs = principal_rotation(ba, bb)
    pa = (codes_a @ rot.T) @ dirs
    pb = codes_b @ dirs
    ratio = np.sqrt((pb**2).mean(axis=0) / np.maximum((pa**2).mean(axis=0), 1e-30))
    ratio = np.clip(ratio, 1.0 / cfg.max_scale, cfg.max_scale)
    scale = np.eye(rot.shape[0]) + dirs @ np.diag(ratio - 1.0) @ dirs.T
    cosines = np.clip(np.linalg.svd(ba.T @ bb, compute_uv=False), -1.0, 1.0)
    report = {
        "span_dims": [int(ba.shape[1]), int(bb.shape[1])],
        "largest_span_angle_deg": float(np.degrees(np.arccos(cosines.min()))),
        "amplitude_ratio_range": [float(ratio.min()), float(ratio.max())],
    }
    return scale @ rot, report


def split_halves(n: int, block: int, seed: int) -> NDArray[np.bool_] | None:
    """Two halves of n consecutive frames, by whole blocks (seeded); None when too few."""
    blocks = np.arange(n) // max(block, 1)
    count = int(blocks.max()) + 1 if n else 0
    if count < 4:
        return None
    first = np.zeros(count, bool)
    first[np.random.default_rng(seed).permutation(count)[: count // 2]] = True
    return first[blocks]


def moments_map(codes_a: F64, codes_b: F64, cfg: AlignConfig) -> tuple[F64, dict[str, Any]]:
    """The closed-form map (D, D) from `codes_a` (already in B's frame) to B's codes, each
    direction of its correction kept only as far as two independent halves of the frames
    agree on it (split-half reliability: the correction's energy along a direction against a
    quarter of the two halves' disagreement there, the variance of the whole-data estimate).
    So a correction the frames do not support — short takes, takes of other expressions —
    shrinks back to the similarity."""
    full, report = rotate_and_scale(codes_a, codes_b, cfg)
    eye = np.eye(full.shape[0])
    half_a = split_halves(codes_a.shape[0], cfg.block, cfg.seed)
    half_b = split_halves(codes_b.shape[0], cfg.block, cfg.seed + 1)
    if half_a is None or half_b is None:
        report["kept"] = 0.0
        report["note"] = "too few frames to check the correction: the similarity is used"
        return eye, report
    t1, _ = rotate_and_scale(codes_a[half_a], codes_b[half_b], cfg)
    t2, _ = rotate_and_scale(codes_a[~half_a], codes_b[~half_b], cfg)
    correction = codes_a @ (full - eye).T
    disagreement = codes_a @ (t1 - t2).T
    _, _, directions = np.linalg.svd(correction, full_matrices=False)
    move = ((correction @ directions.T) ** 2).mean(axis=0)
    noise = ((disagreement @ directions.T) ** 2).mean(axis=0) / 4.0
    keep = np.clip(1.0 - noise / np.maximum(move, 1e-30), 0.0, 1.0)
    shrunk = eye + directions.T @ np.diag(keep) @ directions @ (full - eye)
    report["kept"] = float((keep * move).sum() / max(float(move.sum()), 1e-30))
    return shrunk, report


def narrow_take_warnings(report: dict[str, Any], max_scale: float) -> list[str]:
    """Warnings for a `moments` (or `adversarial`) fit whose amplitude ratio hit its lower
    clip: one character's takes move some direction of the landmarks at most 1/max_scale as
    much as the other's. That is style when both show the same range, but usage when one
    take is narrower (a speech take against a range of motion: measured on the style pair,
    0.359 against the similarity's 0.306), and the fit cannot tell the two apart."""
    out: list[str] = []
    if report.get("method") == "rig":  # the pairs, not the takes' amplitudes, set the map
        return out
    for key, src, dst in (("a_to_b", "A", "B"), ("b_to_a", "B", "A")):
        ratios = report.get(key, {}).get("amplitude_ratio_range")
        if ratios and ratios[0] <= (1.0 + 1e-9) / max_scale:
            out.append(
                f"{src} → {dst}: {dst}'s training takes move some direction of the landmarks "
                f"at most {1.0 / max_scale:g}× as much as {src}'s, so the alignment shrinks "
                f"{src}'s motion there; if {dst}'s takes are narrower than what {dst} does "
                f"(a speech take against a range of motion), give {dst} a range-of-motion take "
                "or use --align similarity"
            )
    return out


def pair_map(x: F64, y: F64, base: F64, pinned: F64, ridge: float) -> F64:
    """T (D, D) with T x_k ≈ y_k for the pairs (rows of `x`, `y`), T p ≈ base p for the
    `pinned` codes, and T − base as small as `ridge` asks elsewhere. Each row is scaled to a
    unit code first, so every shape counts alike and the ridge is one share of any shape."""
    xs = np.concatenate([x, pinned])
    es = np.concatenate([y - x @ base.T, np.zeros_like(pinned)])
    norms = np.maximum(np.linalg.norm(xs, axis=1, keepdims=True), 1e-300)
    xs, es = xs / norms, es / norms
    gram = xs.T @ xs + ridge * np.eye(xs.shape[1])
    return base + np.linalg.solve(gram, xs.T @ es).T


def rig_alignment(
    match: RigMatch, base_ab: F64, base_ba: F64, cfg: AlignConfig
) -> tuple[F64, F64, dict[str, Any]]:
    """T_AB, T_BA on the rigs' shape pairs (`align.rig`), shapes without a partner held to
    the base map."""
    x, y, _ = match.pair_codes()
    t_ab = pair_map(x, y, base_ab, match.codes_a[match.unmatched_a], cfg.rig_ridge)
    t_ba = pair_map(y, x, base_ba, match.codes_b[match.unmatched_b], cfg.rig_ridge)

    def residual(t: F64, u: F64, v: F64) -> float:
        return float(np.linalg.norm(u @ t.T - v) / max(float(np.linalg.norm(v)), 1e-300))

    report = {
        "base": cfg.rig_base,
        "ridge": cfg.rig_ridge,
        "pair_residual": {"a_to_b": residual(t_ab, x, y), "b_to_a": residual(t_ba, y, x)},
        "match": match.report,
    }
    return t_ab, t_ba, report


def resolve_method(cfg: AlignConfig, match: RigMatch | None) -> tuple[str, str]:
    """(method, why): what `auto` becomes for these characters."""
    pairs = 0 if match is None else len(match.pairs)
    if cfg.method == "rig" and pairs < MIN_RIG_PAIRS:
        why = (
            "a character has no morph targets"
            if match is None
            else f"the rigs share only {pairs} shape pair(s)"
        )
        raise FaceretError(f"--align rig: {why} (it needs at least {MIN_RIG_PAIRS})")
    if cfg.method != "auto":
        return cfg.method, "asked for"
    if match is None:
        return "moments", "a character has no morph targets, so no rig to pair"
    if pairs < MIN_RIG_PAIRS:
        return "moments", f"the rigs share only {pairs} shape pair(s) (fewer than {MIN_RIG_PAIRS})"
    return "rig", f"both characters have rigs: {pairs} shape pairs"


def fit_alignment(
    codes_a: F64,
    codes_b: F64,
    turn_ab: F64,
    turn_ba: F64,
    cfg: AlignConfig,
    progress: bool = False,
    match: RigMatch | None = None,
) -> Alignment:
    """T_AB, T_BA from each character's training codes in its own frame, (F, 264) each, the
    similarity turns between the frames and (for `rig`, `auto`) the rigs' shape pairs."""
    if cfg.method not in ALIGNMENTS:
        raise FaceretError(f"--align: '{cfg.method}' is not one of {', '.join(ALIGNMENTS)}")
    method, why = resolve_method(cfg, match)
    if method == "similarity":
        return Alignment(turn_ab, turn_ba, {"method": "similarity", "why": why})
    report: dict[str, Any] = {"method": method, "why": why}
    if method == "rig" and cfg.rig_base == "similarity":
        t_ab, t_ba = turn_ab, turn_ba
    else:
        in_b = codes_a @ turn_ab.T
        in_a = codes_b @ turn_ba.T
        m_ab, rep_ab = moments_map(in_b, codes_b, cfg)
        m_ba, rep_ba = moments_map(in_a, codes_a, cfg)
        t_ab, t_ba = m_ab @ turn_ab, m_ba @ turn_ba
        report.update({"a_to_b": rep_ab, "b_to_a": rep_ba})
    if method == "rig" and match is not None:
        t_ab, t_ba, report["rig"] = rig_alignment(match, t_ab, t_ba, cfg)
    if method == "adversarial":
        t_ab, t_ba, log = adversarial_refine(codes_a, codes_b, t_ab, t_ba, cfg, progress)
        report["adversarial"] = log
    return Alignment(t_ab, t_ba, report)


def adversarial_refine(
    codes_a: F64,
    codes_b: F64,
    t_ab: F64,
    t_ba: F64,
    cfg: AlignConfig,
    progress: bool = False,
) -> tuple[F64, F64, dict[str, Any]]:
    """The paper's adversarial loss on the latents, from the closed-form maps."""
    import torch
    from torch import nn

    gen = torch.Generator().manual_seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    unit = float(np.sqrt((codes_b**2).mean()))  # work in units of B's rms code
    za = torch.from_numpy(codes_a / unit).float()
    zb = torch.from_numpy(codes_b / unit).float()
    d = za.shape[1]
    init_ab = torch.from_numpy(t_ab).float()
    init_ba = torch.from_numpy(t_ba).float()
    ab = nn.Parameter(init_ab.clone())
    ba = nn.Parameter(init_ba.clone())

    def critic() -> nn.Module:
        return nn.Sequential(
            nn.Linear(d, cfg.hidden),
            nn.LeakyReLU(0.2),
            nn.Linear(cfg.hidden, cfg.hidden),
            nn.LeakyReLU(0.2),
            nn.Linear(cfg.hidden, 1),
            nn.Sigmoid(),
        )

    c_a, c_b = critic(), critic()
    opt_g = torch.optim.Adam([ab, ba], lr=cfg.lr_generator)
    opt_d = torch.optim.Adam([*c_a.parameters(), *c_b.parameters()], lr=cfg.lr_discriminator)

    def batch(z: torch.Tensor) -> torch.Tensor:
        return z[torch.randint(0, z.shape[0], (cfg.batch_size,), generator=gen)]

    def sq(x: torch.Tensor) -> torch.Tensor:
        return (x * x).sum(dim=1).mean()

    log: list[dict[str, float]] = []
    bar = tqdm(range(cfg.iterations), desc="adversarial alignment", disable=not progress)
    for it in bar:
        xa, xb = batch(za), batch(zb)
        fake_b, fake_a = xa @ ab.T, xb @ ba.T
        anchor = sq(fake_b - xa @ init_ab.T) + sq(fake_a - xb @ init_ba.T)
        cyc = sq(fake_b @ ba.T - xa) + sq(fake_a @ ab.T - xb)
        adv = ((c_b(fake_b) - 1) ** 2).mean() + ((c_a(fake_a) - 1) ** 2).mean()
        loss_g = cfg.w_anchor * anchor + cfg.w_cyc * cyc + cfg.w_adv * adv
        opt_g.zero_grad()
        loss_g.backward()
        opt_g.step()
        if it % cfg.discriminator_every == 0:
            fb, fa = fake_b.detach(), fake_a.detach()
            loss_d = 0.5 * (
                ((c_b(xb) - 1) ** 2).mean()
                + (c_b(fb) ** 2).mean()
                + ((c_a(xa) - 1) ** 2).mean()
                + (c_a(fa) ** 2).mean()
            )
            opt_d.zero_grad()
            loss_d.backward()
            opt_d.step()
        if it % 100 == 0 or it == cfg.iterations - 1:
            log.append(
                {
                    "iteration": it,
                    "anchor": float(anchor),
                    "cycle": float(cyc),
                    "adversarial": float(adv),
                }
            )
    return ab.detach().double().numpy(), ba.detach().double().numpy(), {"log": log}


__all__ = [
    "ALIGNMENTS",
    "MIN_RIG_PAIRS",
    "AlignConfig",
    "Alignment",
    "fit_alignment",
    "moments_map",
    "pair_map",
    "resolve_method",
    "rig_alignment",
    "principal_rotation",
    "rotate_and_scale",
    "similarity_matrix",
    "span_basis",
]
