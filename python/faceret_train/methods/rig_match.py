"""Shape correspondence between the two characters' rigs, found without pairs of frames
(issue 16: retargeting through the rigs).

A rig is a list of its character's own elementary motions: each morph target alone moves the
88 landmarks in a way of its own (its *shape code*, 264 numbers, the same latent the anchored
configuration uses). Turned into B's frame by the similarity between the rest landmark sets,
A's jaw-open code points the way B's jaw-open code points, A's left smile the way B's left
smile does, whatever the two characters' shapes and meshes. So the shapes can be paired:

- `motion`: one to one, by the cosine of the codes and the ratio of their lengths (the
  Hungarian assignment, `one_to_one`); a pair needs a cosine of at least `min_cosine`, and
  shapes that hardly move the landmarks (below `min_motion` of the rig's largest shape) take
  no part. `soft` first pairs each shape
  of either rig that a non-negative combination of at most `soft_terms` of the other's
  explains clearly better than any single one (by `merge_gain` in cosine) with that
  combination — for rigs whose vocabularies differ: one rig's `mouthSmile` is the other's
  left plus right — then the rest one to one.
- `names`: the targets' names, normalised as curves bind to them (`names.canonical_name`:
  ARKit camelCase, ICT-FaceKit `_L`/`_R`, any case and separators, prefixes such as
  `blendShape1.` or `shapes.`); a shape one rig has as left and right halves (ICT's
  `browInnerUp_L`/`_R`) pairs with their sum.
- `auto` (default): names where both rigs have the name and its motion does not contradict
  it (cosine at least `name_min_cosine`: a mislabelled or mirrored shape falls to motion),
  motion for the shapes left over.

The names are a check either way: the report says how far motion matching alone agrees with
them. `align.rig_alignment` fits T_AB and T_BA on the pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import FaceretError
from ..core.names import canonical_name
from ..data import Character

F64 = NDArray[np.float64]
MATCHES = ("auto", "names", "motion")
PAIRINGS = ("one-to-one", "soft")
MIX_FLOOR = 0.1  # a soft mix keeps the terms that carry at least this share of its largest


@dataclass(frozen=True)
class MatchConfig:
    mode: str = "auto"  # auto | names | motion
    pairing: str = "soft"  # how motion pairs shapes: soft | one-to-one
    min_cosine: float = 0.3  # a motion pair's codes point at least this much the same way
    magnitude_weight: float = 0.5  # how much the codes' lengths count in the assignment
    name_min_cosine: float = 0.2  # a name pair whose motion points elsewhere is not trusted
    min_motion: float = 0.02  # shapes moving the landmarks less (× the rig's largest) sit out
    soft_terms: int = 3  # most shapes of the other rig in one soft combination
    merge_gain: float = 0.1  # soft: a mix must beat the best single shape by this cosine


@dataclass
class ShapePair:
    """A's shape `a` (weights over A's morph targets) is B's shape `b` (over B's)."""

    a: F64
    b: F64
    source: str  # "names" | "motion"
    cosine: float  # of the two codes, in B's frame
    label: str


@dataclass
class RigMatch:
    """The pairs, each rig's shape codes (M, 264) in its own frame, and what was found."""

    pairs: list[ShapePair]
    codes_a: F64
    codes_b: F64
    unmatched_a: list[int] = field(default_factory=list)  # moving shapes of A in no pair
    unmatched_b: list[int] = field(default_factory=list)
    report: dict[str, Any] = field(default_factory=dict)

    def pair_codes(self) -> tuple[F64, F64, F64]:
        """(x, y, cosine): the pairs' codes, A's (n, 264) in A's frame and B's in B's."""
        x = np.array([p.a @ self.codes_a for p in self.pairs]).reshape(-1, self.codes_a.shape[1])
        y = np.array([p.b @ self.codes_b for p in self.pairs]).reshape(-1, self.codes_b.shape[1])
        return x, y, np.array([p.cosine for p in self.pairs], np.float64)


def shape_codes(ch: Character) -> F64:
    """(M, 264): each morph target's motion of the 88 landmarks, alone at weight 1."""
    deltas = np.asarray(ch.mesh.morph_deltas, np.float64)
    if deltas.size == 0:
        return np.zeros((0, 3 * ch.landmarks.size))
    return deltas[:, ch.landmarks].reshape(deltas.shape[0], -1)


def _binding(key: str, keys: list[str]) -> F64 | None:
    """Weights over a rig's targets for the shape `key`: the target of that name, else the
    sum of its left and right halves; None when the rig has neither."""
    w = np.zeros(len(keys))
    if key in keys:
        w[keys.index(key)] = 1.0
        return w
    halves = [keys.index(k) for k in (key + "left", key + "right") if k in keys]
    if len(halves) < 2:
        return None
    w[halves] = 1.0
    return w


def cosine(u: F64, v: F64) -> float:
    nu, nv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    return float(u @ v) / (nu * nv) if nu > 0 and nv > 0 else 0.0


def name_pairs(names_a: list[str], names_b: list[str]) -> list[tuple[F64, F64, str]]:
    """Every shape both rigs name, as (A weights, B weights, label), each key once."""
    ka = [canonical_name(n) for n in names_a]
    kb = [canonical_name(n) for n in names_b]
    out, seen = [], set()
    for key, label in [*zip(ka, names_a, strict=True), *zip(kb, names_b, strict=True)]:
        if key in seen:
            continue
        seen.add(key)
        wa, wb = _binding(key, ka), _binding(key, kb)
        if wa is not None and wb is not None:
            out.append((wa, wb, label))
    return out


def _cosines(ca: F64, cb: F64) -> F64:
    na = np.linalg.norm(ca, axis=1, keepdims=True)
    nb = np.linalg.norm(cb, axis=1, keepdims=True)
    return (ca @ cb.T) / np.maximum(na * nb.T, 1e-300)


def one_to_one(
    ca: F64, cb: F64, min_cosine: float, magnitude_weight: float = 0.0
) -> list[tuple[int, int, float]]:
    """(i, j, cosine): the assignment of A's codes `ca` to B's `cb` (both in B's frame) that
    maximises the summed score cosine × (smaller / larger length)^`magnitude_weight`, pairs
    below `min_cosine` dropped. The length counts because the similarity has already scaled
    A to B: an artist's jaw drop and lip press differ in size as much as in direction (a
    mouthClose points nearly where a mouthShrugLower does, at a sixth of its length)."""
    from scipy.optimize import linear_sum_assignment

    if ca.shape[0] == 0 or cb.shape[0] == 0:
        return []
    cos = _cosines(ca, cb)
    na, nb = np.linalg.norm(ca, axis=1), np.linalg.norm(cb, axis=1)
    ratio = np.minimum.outer(na, nb) / np.maximum(np.maximum.outer(na, nb), 1e-300)
    rows, cols = linear_sum_assignment(-(cos * ratio**magnitude_weight))
    return [(int(i), int(j), float(cos[i, j])) for i, j in zip(rows, cols, strict=True)
            if cos[i, j] >= min_cosine]  # fmt: skip


def soft_combination(code: F64, cb: F64, terms: int) -> tuple[F64, float]:
    """(β, cosine): `code` as a non-negative combination of at most `terms` of B's codes
    `cb` (non-negative least squares, then refitted on its largest terms, those of at least
    `MIX_FLOOR` of the largest one's part)."""
    from scipy.optimize import nnls

    beta, _ = nnls(cb.T, code)
    share = beta * np.linalg.norm(cb, axis=1)  # each term's part of the mix
    keep = np.argsort(-share)[:terms]
    keep = keep[share[keep] >= MIX_FLOOR * max(float(share.max(initial=0.0)), 1e-300)]
    if keep.size < np.count_nonzero(beta):
        sub, _ = nnls(cb[keep].T, code)
        beta = np.zeros_like(beta)
        beta[keep] = sub
    return beta, cosine(beta @ cb, code)


def _moving(codes: F64, share: float) -> NDArray[np.bool_]:
    norms = np.linalg.norm(codes, axis=1)
    return norms > share * max(float(norms.max(initial=0.0)), 1e-300)


def _used(pairs: list[ShapePair], side: str, m: int) -> NDArray[np.bool_]:
    used = np.zeros(m, bool)
    for p in pairs:
        used |= getattr(p, side) != 0
    return used


def _unit(m: int, i: int) -> F64:
    w = np.zeros(m)
    w[i] = 1.0
    return w


def _merges(
    src: F64, dst: F64, free_src: NDArray[np.int64], free_dst: NDArray[np.int64],
    cfg: MatchConfig,
) -> list[tuple[int, F64, float]]:  # fmt: skip
    """(shape of `src`, weights over `dst`, cosine): the shapes of `src` that the sum of a few
    of `dst`'s shapes explains clearly better (by `merge_gain` in cosine) than any one of
    them does, each part pointing the shape's way (cosine ≥ `min_cosine`) and having it as
    its own closest shape — one rig's `mouthSmile` is the other's left plus right, not a
    smile plus the cheek squint that is some other shape's partner. The parts are chosen by
    non-negative least squares and summed at weight 1."""
    out = []
    if free_dst.size == 0 or free_src.size == 0:
        return out
    cos = _cosines(src[free_src], dst[free_dst])
    closest = np.argmax(cos, axis=0)  # each of dst's shapes: its closest shape of src
    for k, i in enumerate(free_src):
        alike = np.flatnonzero((cos[k] >= cfg.min_cosine) & (closest == k))
        if alike.size < 2:
            continue
        beta, _ = soft_combination(src[i], dst[free_dst[alike]], cfg.soft_terms)
        parts = free_dst[alike[beta > 0]]
        if parts.size < 2:
            continue
        # the parts at weight 1 each, as a rig's weights mean them (both halves at the
        # whole's weight): their sizes against the shape's are style, for T to carry
        mixed = cosine(dst[parts].sum(axis=0), src[i])
        if mixed - cos[k].max() < cfg.merge_gain:
            continue
        w = np.zeros(dst.shape[0])
        w[parts] = 1.0
        out.append((int(i), w, mixed))
    return out


def _motion_pairs(
    a_in_b: F64, cb: F64, free_a: NDArray[np.int64], free_b: NDArray[np.int64], cfg: MatchConfig,
    names_a: list[str], names_b: list[str],
) -> list[ShapePair]:  # fmt: skip
    """Pairs by motion among A's shapes `free_a` and B's `free_b`: one to one; with `soft`,
    first the shapes of either rig that a mix of the other's explains clearly better than
    any single shape (`_merges`), then one to one among the rest."""
    m_a, m_b = a_in_b.shape[0], cb.shape[0]
    out = []
    if cfg.pairing == "soft":  # B's shapes that are mixes of A's, then A's of B's, apart
        for j, wa, cos in _merges(cb, a_in_b, free_b, free_a, cfg):
            parts = " + ".join(f"{wa[i]:.2f} {names_a[i]}" for i in np.flatnonzero(wa))
            out.append(ShapePair(wa, _unit(m_b, j), "motion", cos, f"{parts} ↔ {names_b[j]}"))
        free_a = np.setdiff1d(free_a, np.flatnonzero(_used(out, "a", m_a)))
        free_b = np.setdiff1d(free_b, np.flatnonzero(_used(out, "b", m_b)))
        for i, wb, cos in _merges(a_in_b, cb, free_a, free_b, cfg):
            parts = " + ".join(f"{wb[j]:.2f} {names_b[j]}" for j in np.flatnonzero(wb))
            out.append(ShapePair(_unit(m_a, i), wb, "motion", cos, f"{names_a[i]} ↔ {parts}"))
        free_a = np.setdiff1d(free_a, np.flatnonzero(_used(out, "a", m_a)))
        free_b = np.setdiff1d(free_b, np.flatnonzero(_used(out, "b", m_b)))
    for i, j, cos in one_to_one(a_in_b[free_a], cb[free_b], cfg.min_cosine, cfg.magnitude_weight):
        ia, jb = int(free_a[i]), int(free_b[j])
        label = f"{names_a[ia]} ↔ {names_b[jb]}"
        out.append(ShapePair(_unit(m_a, ia), _unit(m_b, jb), "motion", cos, label))
    return out


def names_agreement(
    a_in_b: F64, cb: F64, names_a: list[str], names_b: list[str], cfg: MatchConfig
) -> dict[str, Any]:
    """How far motion matching alone (one to one, every moving shape) agrees with the
    names, on the shapes both rigs name as single targets."""
    ma, mb = _moving(a_in_b, cfg.min_motion), _moving(cb, cfg.min_motion)
    ia, ib = np.flatnonzero(ma), np.flatnonzero(mb)
    found = one_to_one(a_in_b[ia], cb[ib], -1.0, cfg.magnitude_weight)
    by_motion = {int(ia[i]): int(ib[j]) for i, j, _ in found}
    truth = {}
    for wa, wb, _ in name_pairs(names_a, names_b):
        if wa.sum() == 1 and wb.sum() == 1:
            i, j = int(np.argmax(wa)), int(np.argmax(wb))
            if ma[i] and mb[j]:
                truth[i] = j
    agree = [i for i, j in truth.items() if by_motion.get(i) == j]
    misses = [
        f"{names_a[i]} → {names_b[by_motion[i]] if i in by_motion else 'nothing'}"
        for i in truth if i not in agree
    ]  # fmt: skip
    return {"named": len(truth), "agree": len(agree), "misses": misses}


def match_rigs(a: Character, b: Character, turn_ab: F64, cfg: MatchConfig) -> RigMatch:
    """The shape pairs of A's and B's rigs (`turn_ab`: the similarity from A's frame to
    B's, (264, 264) in column convention)."""
    if cfg.mode not in MATCHES:
        raise FaceretError(f"--match: '{cfg.mode}' is not one of {', '.join(MATCHES)}")
    if cfg.pairing not in PAIRINGS:
        raise FaceretError(f"--pairing: '{cfg.pairing}' is not one of {', '.join(PAIRINGS)}")
    names_a, names_b = list(a.mesh.morph_names), list(b.mesh.morph_names)
    ca, cb = shape_codes(a), shape_codes(b)
    a_in_b = ca @ turn_ab.T
    moving_a, moving_b = _moving(a_in_b, cfg.min_motion), _moving(cb, cfg.min_motion)
    pairs: list[ShapePair] = []
    distrusted: list[str] = []
    if cfg.mode in ("auto", "names"):
        for wa, wb, label in name_pairs(names_a, names_b):
            if not (moving_a[wa != 0].any() and moving_b[wb != 0].any()):
                continue
            cos = cosine(wa @ a_in_b, wb @ cb)
            if cfg.mode == "auto" and cos < cfg.name_min_cosine:
                distrusted.append(f"{label} (cosine {cos:.2f})")
                continue
            pairs.append(ShapePair(wa, wb, "names", cos, label))
    if cfg.mode in ("auto", "motion"):
        free_a = np.flatnonzero(moving_a & ~_used(pairs, "a", len(names_a)))
        free_b = np.flatnonzero(moving_b & ~_used(pairs, "b", len(names_b)))
        pairs += _motion_pairs(a_in_b, cb, free_a, free_b, cfg, names_a, names_b)
    unmatched_a = np.flatnonzero(moving_a & ~_used(pairs, "a", len(names_a))).tolist()
    unmatched_b = np.flatnonzero(moving_b & ~_used(pairs, "b", len(names_b))).tolist()
    report = {
        "mode": cfg.mode,
        "pairing": cfg.pairing,
        "shapes": [len(names_a), len(names_b)],
        "moving_shapes": [int(moving_a.sum()), int(moving_b.sum())],
        "pairs": len(pairs),
        "by_names": sum(p.source == "names" for p in pairs),
        "by_motion": sum(p.source == "motion" for p in pairs),
        "names_distrusted": distrusted,
        "unmatched_a": [names_a[i] for i in unmatched_a],
        "unmatched_b": [names_b[i] for i in unmatched_b],
        "names_agreement": names_agreement(a_in_b, cb, names_a, names_b, cfg),
        "pair_list": [
            {"pair": p.label, "by": p.source, "cosine": round(p.cosine, 3)} for p in pairs
        ],  # fmt: skip
    }
    return RigMatch(pairs, ca, cb, unmatched_a, unmatched_b, report)


def match_summary(report: dict[str, Any]) -> str:
    """One line for `fit`'s output."""
    agree = report["names_agreement"]
    text = (
        f"rig match ({report['mode']}): {report['pairs']} shape pairs "
        f"({report['by_names']} by names, {report['by_motion']} by motion) of "
        f"{report['moving_shapes'][0]} / {report['moving_shapes'][1]} moving shapes"
    )
    if agree["named"]:
        text += (
            f"; motion alone agrees with the names on {agree['agree']} of {agree['named']}"
            + (f" ({', '.join(agree['misses'][:4])}" if agree["misses"] else "")
            + (", ..." if len(agree["misses"]) > 4 else "")
            + (")" if agree["misses"] else "")
        )
    if report["names_distrusted"]:
        text += f"; names not trusted (motion disagrees): {', '.join(report['names_distrusted'])}"
    return text


__all__ = [
    "MATCHES",
    "PAIRINGS",
    "MatchConfig",
    "RigMatch",
    "ShapePair",
    "match_rigs",
    "match_summary",
    "name_pairs",
    "one_to_one",
    "shape_codes",
    "soft_combination",
]
