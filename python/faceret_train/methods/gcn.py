"""The `gcn` configuration: the paper's graph-convolution decoders with landmark unpooling and
its three losses, on the anchored latent, with the two terms the paper names as future work.

Why not the paper's free latent: nothing but the adversarial term ties E_A's codes to E_B's, so
`--config paper` retargets nothing (docs/results.md, Training results). Here the pooled latent
of each character *is* its anchored code — the 88 landmarks' motion from the rest pose, on the
pooled graph's 88 nodes (the anchored latent as input) — mapped from A to B by the learned
alignment T_AB (`align.py`, `auto` by default: through the rigs when both have them). What the
networks learn is each decoder:

    D_c(z) = A_c(z) + σ_c · G_c(z / ζ_c)

the closed-form decoder of `anchored` (A_c: the RBF through the rest landmarks and the ridge
residual on the code's clamped coordinates, fitted on the character's own frames) plus a
graph-convolution decoder G_c of the paper's shape (pooled graph convolutions, unpooling to the
mesh by the landmark regions, mesh graph convolutions, batch normalisation, ELU), with σ_c, ζ_c
the root-mean-square training displacement and code. (On the RBF alone the paper-sized G_c
reconstructs poorly — measured 0.87 relative error on the style pair, worse than the RBF — so
it learns what the closed form leaves: non-linear detail, smoothness, the adversarial match.)
Losses per step, on a batch of 32 frames of A and of B (x; z = the code; T = T_AB or T_BA):

- L_rec = |D_A(z_a) − x_a|² + |D_B(z_b) − x_b|²                  (each on its own frames)
- L_cyc = |D_A(T_BA E_B(D_B(T_AB z_a))) − x_a|² + the same from B  (E_c: the landmarks' motion)
- L_adv = (C_B(D_B(T_AB z_a)) − 1)² + (C_A(D_A(T_BA z_b)) − 1)²   (least squares, sigmoid C)
- L_lap = |(I − Â) σ G(·)|² on every decoder output: a Laplacian smoothness term
- L_temp = |G(t+1) − 2 G(t) + G(t−1)|² on triples of consecutive A frames decoded on B: the
  learned part adds no frame-to-frame jitter

weighted 1 / 1 / 0.25 / `w_lap` / `w_temp`, every length divided by σ_c; Adam 1e-3 (decoders)
and 1e-4 (the paper's encoder-shaped discriminators), one discriminator step per five. The
exported graph is D_B(T_AB E_A(x)) and D_A(T_BA E_B(x)) on the bundle's table inputs, with the
anchored decoder's vertex bound.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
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
from ..data import Character, CharacterData, prepare_character
from .align import AlignConfig
from .anchored import TENSORS as ANCHORED_TENSORS
from .anchored import (
    AnchoredConfig,
    AnchoredGraph,
    align_characters,
    bound_lengths,
    decoder_tensors,
    fit_decoder,
    landmark_motion,
    soft_clamp,
)
from .anchored import Decoder as ClosedFormDecoder
from .base import FitJob, FitOptions, FitResult, Method, data_overrides, plateau_iteration
from .paper.model import (
    LANDMARKS,
    Decoder,
    Discriminator,
    GatherOps,
    NetShape,
    SparseOps,
    batch_norms,
    set_statistics_tracking,
)
from .rig_match import MatchConfig

NAME = "gcn"
NORMALISATION = "none (landmark codes and displacements in units of their training rms)"


@dataclass(frozen=True)
class GcnConfig:
    name: str = NAME
    align: str = "auto"  # as anchored's (align.py)
    match: str = "auto"
    pairing: str = "soft"
    mesh_channels: tuple[int, ...] = (16,)
    pooled_channels: tuple[int, ...] = (64, 64)
    activation: str = "elu"
    batch_size: int = 32
    lr_generator: float = 1e-3
    lr_discriminator: float = 1e-4
    discriminator_every: int = 5
    w_rec: float = 1.0
    w_cyc: float = 1.0
    w_adv: float = 0.25
    w_lap: float = 0.1
    w_temp: float = 0.1
    iterations: int = 400  # measured: the loss plateaus near 350–400 (docs/results.md)
    log_every: int = 50
    calibration_frames: int = 1024
    frames: int | None = None
    test_fraction: float = 0.2
    std_floor: float = 0.01
    seed: int = 0

    @property
    def net_shape(self) -> NetShape:
        return NetShape(self.mesh_channels, self.pooled_channels, 3, self.activation)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> GcnConfig:
        return config_from_json(GcnConfig, d, "gcn configuration")


class CharacterDecoder(nn.Module):
    """D_c(z) = A_c(z) + σ_c · G_c(z / ζ_c) on node-major codes (88, B, 3) → (V, B, 3)."""

    def __init__(
        self, closed: ClosedFormDecoder, shape: NetShape, sigma: float, zeta: float
    ) -> None:
        super().__init__()
        self.net = Decoder(shape)
        # the last layer starts at zero: D_c starts as the closed form, and training moves it
        # only where the losses ask
        nn.init.zeros_(self.net.out.conv.weight)
        nn.init.zeros_(self.net.out.conv.bias)
        for name in ("rbf", "basis", "lo", "hi", "soft", "u", "vt"):
            self.register_buffer(name, torch.from_numpy(getattr(closed, name).astype(np.float32)))
        self.sigma, self.zeta = float(sigma), float(zeta)

    def prior(self, z: Tensor) -> Tensor:
        """A_c(z): the anchored configuration's decoder (before its vertex bound)."""
        k, b, c = z.shape
        rbf = self.rbf @ z.reshape(k, b * c)  # (V, B·3)
        flat = z.permute(1, 0, 2).reshape(b, k * c)
        coeff = soft_clamp(flat @ self.basis, self.lo, self.hi, self.soft)
        residual = ((coeff @ self.u) @ self.vt).reshape(b, -1, c).permute(1, 0, 2)
        return rbf.reshape(-1, b, c) + residual

    def learned(self, z: Tensor, ops: Any) -> Tensor:
        return self.net(z / self.zeta, ops) * self.sigma

    def forward(self, z: Tensor, ops: Any) -> tuple[Tensor, Tensor]:
        """(displacement, its learned part)."""
        g = self.learned(z, ops)
        return self.prior(z) + g, g


def _codes_node_major(codes: np.ndarray) -> Tensor:
    """(F, 264) → (88, F, 3) float32."""
    f = codes.shape[0]
    return torch.from_numpy(codes.reshape(f, -1, 3).transpose(1, 0, 2).astype(np.float32))


def _motion_node_major(frames: np.ndarray, rest: np.ndarray) -> Tensor:
    return torch.from_numpy((frames - rest[None]).transpose(1, 0, 2).astype(np.float32))


def _rms_length(x: np.ndarray) -> float:
    """Root-mean-square length of the 3-vectors along the last axis."""
    return float(np.sqrt((np.asarray(x, np.float64) ** 2).sum(axis=-1).mean()))


def _lap(y: Tensor, ops: SparseOps) -> Tensor:
    return y - ops.mesh_conv(y)


def _ls(p: Tensor, target: float) -> Tensor:
    return ((p - target) ** 2).mean()


def _map(z: Tensor, t: Tensor) -> Tensor:
    """Codes (88, B, 3) mapped by a (264, 264) matrix (column convention)."""
    k, b, _ = z.shape
    flat = z.permute(1, 0, 2).reshape(b, k * 3) @ t.T
    return flat.reshape(b, k, 3).permute(1, 0, 2)


class GcnTrainer:
    """One gcn run: both decoders and discriminators, the fixed alignment maps."""

    def __init__(
        self,
        cfg: GcnConfig,
        data_a: CharacterData,
        data_b: CharacterData,
        t_ab: np.ndarray,
        t_ba: np.ndarray,
        closed: tuple[ClosedFormDecoder, ClosedFormDecoder],
    ) -> None:
        torch.manual_seed(cfg.seed)
        self.cfg = cfg
        self.chars = (data_a.character, data_b.character)
        self.ops = tuple(SparseOps(ch.tables) for ch in self.chars)
        self.rest = tuple(ch.mesh.positions.astype(np.float64) for ch in self.chars)
        self.codes = [landmark_motion(d.train, d.character) for d in (data_a, data_b)]
        self.motion = [
            _motion_node_major(d.train, r) for d, r in zip((data_a, data_b), self.rest, strict=True)
        ]
        sig = [_rms_length(m.numpy()) for m in self.motion]
        zet = [_rms_length(c.reshape(c.shape[0], -1, 3)) for c in self.codes]
        self.sigma = [max(s, 1e-12) for s in sig]
        self.decoders = nn.ModuleList(
            CharacterDecoder(d, cfg.net_shape, s, max(z, 1e-12))
            for d, s, z in zip(closed, self.sigma, zet, strict=True)
        )
        self.discs = nn.ModuleList(Discriminator(cfg.net_shape) for _ in range(2))
        set_statistics_tracking(self.decoders, False)
        self.t = (torch.from_numpy(t_ab).float(), torch.from_numpy(t_ba).float())
        self.z = [_codes_node_major(c) for c in self.codes]
        self.order_a = data_a.train_idx  # consecutive frames for the temporal term
        self.opt_g = torch.optim.Adam(self.decoders.parameters(), lr=cfg.lr_generator)
        self.opt_d = torch.optim.Adam(self.discs.parameters(), lr=cfg.lr_discriminator)
        self.sampler = torch.Generator().manual_seed(cfg.seed + 1)
        self.iteration = 0
        self.log: list[dict[str, float]] = []
        o = self.order_a
        # positions p whose training frames p, p+1, p+2 are consecutive frames of the take
        self.triples = np.flatnonzero((o[2:] == o[1:-1] + 1) & (o[1:-1] == o[:-2] + 1))

    def _pick(self, n: int) -> Tensor:
        return torch.randint(0, n, (self.cfg.batch_size,), generator=self.sampler)

    def step(self) -> dict[str, float]:
        c, (da, db), (oa, ob) = self.cfg, self.decoders, self.ops
        ia, ib = self._pick(self.z[0].shape[1]), self._pick(self.z[1].shape[1])
        za, zb = self.z[0][:, ia], self.z[1][:, ib]
        xa, xb = self.motion[0][:, ia], self.motion[1][:, ib]
        sa, sb = self.sigma
        rec_a, ga = da(za, oa)
        rec_b, gb = db(zb, ob)
        rec = ((rec_a - xa) / sa).pow(2).mean() + ((rec_b - xb) / sb).pow(2).mean()
        zab, zba = _map(za, self.t[0]), _map(zb, self.t[1])
        ab, gab = db(zab, ob)
        ba, gba = da(zba, oa)
        lm_a = torch.from_numpy(self.chars[0].landmarks)
        lm_b = torch.from_numpy(self.chars[1].landmarks)
        back_a, _ = da(_map(ab.index_select(0, lm_b), self.t[1]), oa)
        back_b, _ = db(_map(ba.index_select(0, lm_a), self.t[0]), ob)
        cyc = ((back_a - xa) / sa).pow(2).mean() + ((back_b - xb) / sb).pow(2).mean()
        for p in self.discs.parameters():
            p.requires_grad_(False)
        adv = _ls(self.discs[1](ab / sb, ob), 1.0) + _ls(self.discs[0](ba / sa, oa), 1.0)
        for p in self.discs.parameters():
            p.requires_grad_(True)
        lap = sum(
            (_lap(g, o) / s).pow(2).mean()
            for g, o, s in ((ga, oa, sa), (gb, ob, sb), (gab, ob, sb), (gba, oa, sa))
        )
        temp = self._temporal()
        loss = c.w_rec * rec + c.w_cyc * cyc + c.w_adv * adv + c.w_lap * lap + c.w_temp * temp
        self.opt_g.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_g.step()
        out = {
            "loss_g": float(loss.detach()),
            "rec": float(rec.detach()),
            "cyc": float(cyc.detach()),
            "adv_g": float(adv.detach()),
            "lap": float(lap.detach()),
            "temp": float(temp.detach()),
        }
        self.iteration += 1
        if self.iteration % c.discriminator_every == 0:
            real = (
                _ls(self.discs[1](xb / sb, ob), 1.0)
                + _ls(self.discs[0](xa / sa, oa), 1.0)
                + _ls(self.discs[1](ab.detach() / sb, ob), 0.0)
                + _ls(self.discs[0](ba.detach() / sa, oa), 0.0)
            )
            loss_d = 0.5 * real
            self.opt_d.zero_grad(set_to_none=True)
            loss_d.backward()
            self.opt_d.step()
            out["loss_d"] = float(loss_d.detach())
        return out

    def _temporal(self) -> Tensor:
        if self.triples.size == 0:
            return torch.zeros(())
        n = min(self.cfg.batch_size, int(self.triples.size))
        pick = self.triples[torch.randint(0, self.triples.size, (n,), generator=self.sampler)]
        z = self.z[0]
        seq = [_map(z[:, torch.from_numpy(pick + k)], self.t[0]) for k in range(3)]
        g = [self.decoders[1].learned(s, self.ops[1]) for s in seq]
        return ((g[2] - 2 * g[1] + g[0]) / self.sigma[1]).pow(2).mean()

    @torch.no_grad()
    def calibrate(self) -> None:
        """Batch-norm statistics for inference on the paths the bundle runs (D_B on A's
        mapped codes, D_A on B's), averaged over fixed batches."""
        pairs = ((1, _map(self.z[0], self.t[0])), (0, _map(self.z[1], self.t[1])))
        for i, z in pairs:
            dec = self.decoders[i]
            for bn in batch_norms(dec):
                bn.reset_statistics(None)
            set_statistics_tracking(dec, True)
            dec.train()
            n = min(int(z.shape[1]), self.cfg.calibration_frames)
            idx = torch.linspace(0, z.shape[1] - 1, n, dtype=torch.float64).round().long()
            for s in range(0, n, self.cfg.batch_size):
                dec.learned(z[:, idx[s : s + self.cfg.batch_size]], self.ops[i])
            set_statistics_tracking(dec, False)
            dec.eval()


class GcnGraph(BundleGraph):
    """The exported graph (docs/bundle.md, BundleGraph): the anchored graph's code and
    closed-form decoder (AnchoredGraph), plus σ · G(z / ζ) on the target's table inputs
    (GatherOps), then the vertex bound and the rest shape."""

    def __init__(self, state: dict[str, Any]) -> None:
        super().__init__()
        cfg = GcnConfig.from_json(state["config"])
        self.closed = AnchoredGraph(state)
        self.decoders = nn.ModuleList()
        for key in ("a", "b"):
            dec = Decoder(cfg.net_shape)
            dec.load_state_dict(state[f"{key}_decoder"])
            self.decoders.append(dec.eval())
        self.sigma = [float(s) for s in state["sigma"]]
        self.zeta = [float(s) for s in state["zeta"]]
        # what the learned part gives for the rest pose, subtracted so rest maps to rest
        for i, key in enumerate("ab"):
            tables = CharacterState.from_json(state[key]).character.tables
            zero = torch.zeros(LANDMARKS, 1, 3)
            with torch.no_grad():
                offset = self.decoders[i](zero, GatherOps.from_tables(tables))[:, 0]
            self.register_buffer(f"{key}_rest_offset", offset * self.sigma[i])

    def _map(self, x: Tensor, src: str, dst: int, turn: Tensor, ops: GatherOps) -> Tensor:
        key = "ab"[dst]
        z = self.closed.code(x, src, turn)  # (F, 264)
        f = z.shape[0]
        # The landmark count spelt out: with 0 frames (the engine's unused half) -1 is ambiguous.
        zn = z.reshape(f, z.shape[1] // 3, 3).transpose(0, 1)  # (88, F, 3)
        g = (self.decoders[dst](zn / self.zeta[dst], ops) * self.sigma[dst]).transpose(0, 1)
        g = g - getattr(self, f"{key}_rest_offset")
        motion = bound_lengths(self.closed.motion(z, key) + g, self.closed.bounds[key])
        rest: Tensor = getattr(self.closed, f"{key}_rest")
        return rest + motion

    def b_from_a(self, a_vertices: Tensor, a: Tables, b: Tables) -> Tensor:
        return self._map(a_vertices, "a", 1, self.closed.a_to_b, GatherOps(*b))

    def a_from_b(self, b_vertices: Tensor, b: Tables, a: Tables) -> Tensor:
        return self._map(b_vertices, "b", 0, self.closed.b_to_a, GatherOps(*a))


def plateau(log: list[dict[str, float]], key: str = "rec", tol: float = 0.02) -> int:
    """The first logged iteration after which the smoothed loss never falls more than `tol`
    (relative) below its value there."""
    return plateau_iteration(log, key, tol)


def fit_gcn(
    *,
    source: Character,
    source_anims: list[str | Path],
    target: Character,
    target_anims: list[str | Path],
    out_dir: str | Path,
    config: GcnConfig,
    progress: bool = True,
    callback: Callable[[int, dict[str, float]], None] | None = None,
) -> dict[str, Any]:
    """Train the gcn configuration, write OUT/checkpoint.pt; returns its state (the training
    summary under "summary")."""
    if config.iterations < 1:
        raise FaceretError("--iterations must be ≥ 1 for --config gcn")
    out = Path(out_dir)
    started = time.perf_counter()
    datas = [
        prepare_character(
            ch,
            list(anims),
            frame_count=config.frames,
            test_fraction=config.test_fraction,
            std_floor_rel=config.std_floor,
            seed=config.seed + i,
        )
        for i, (ch, anims) in enumerate(((source, source_anims), (target, target_anims)))
    ]
    alignment, _ = align_characters(
        source,
        target,
        datas[0],
        datas[1],
        AlignConfig(method=config.align, seed=config.seed),
        MatchConfig(mode=config.match, pairing=config.pairing),
    )
    closed = tuple(fit_decoder(d, AnchoredConfig()) for d in datas)
    trainer = GcnTrainer(
        config,
        datas[0],
        datas[1],
        alignment.a_to_b,
        alignment.b_to_a,
        closed,  # type: ignore[arg-type]
    )
    bar = tqdm(range(config.iterations), desc="gcn", disable=not progress)
    train_started = time.perf_counter()
    for it in bar:
        losses = trainer.step()
        if (it + 1) % config.log_every == 0 or it == config.iterations - 1:
            row = {"iteration": float(it + 1), "elapsed_s": time.perf_counter() - train_started}
            row.update(losses)
            trainer.log.append(row)
            bar.set_postfix(rec=f"{losses['rec']:.4f}", adv=f"{losses['adv_g']:.3f}")
            if callback is not None:
                callback(it + 1, losses)
    train_seconds = time.perf_counter() - train_started
    trainer.calibrate()
    summary = {
        "fit_seconds": round(time.perf_counter() - started, 3),
        "train_seconds": round(train_seconds, 3),
        "ms_per_iteration": round(train_seconds / config.iterations * 1e3, 3),
        "plateau_iteration": plateau(trainer.log),
        "alignment": alignment.report,
        "final": trainer.log[-1] if trainer.log else {},
    }
    state: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "kind": NAME,
        "config": config.to_json(),
        "iteration": trainer.iteration,
        "a": CharacterState.of(datas[0]).to_json(),
        "b": CharacterState.of(datas[1]).to_json(),
        "a_to_b": torch.from_numpy(alignment.a_to_b),
        "b_to_a": torch.from_numpy(alignment.b_to_a),
        "sigma": list(trainer.sigma),
        "zeta": [d.zeta for d in trainer.decoders],
        "summary": summary,
        "log": trainer.log,
    }
    for key, ch, dec, cf in zip("ab", trainer.chars, trainer.decoders, closed, strict=True):
        state[f"{key}_decoder"] = dec.net.state_dict()
        state.update(decoder_tensors(key, ch, cf))
    out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(out / CHECKPOINT_NAME, state)
    return state


# --------------------------------------------------------------------------- the method

TENSORS = ANCHORED_TENSORS  # the closed-form decoder's, which the learned part adds to


def configure(options: FitOptions) -> GcnConfig:
    if options.resume:
        raise FaceretError("--config gcn does not resume: run it again from the start")
    if options.world_size > 1:
        raise FaceretError("--config gcn runs in one process: run it without torchrun")
    overrides = data_overrides(options)
    for key in ("align", "match", "pairing"):
        if getattr(options, key):
            overrides[key] = getattr(options, key)
    if options.iterations is not None:
        overrides["iterations"] = options.iterations
    return replace(GcnConfig(), **overrides)


def fit_job(job: FitJob, config: GcnConfig) -> FitResult:
    torch.set_num_threads(job.options.threads or 1)  # one thread was measured faster (paper)
    state = fit_gcn(**job.inputs(), config=config)
    s = state["summary"]
    line = (
        f"{job.out_dir}: {config.iterations} iterations, {s['ms_per_iteration']:.1f} ms per "
        f"iteration, plateau near iteration {s['plateau_iteration']}, fitted in "
        f"{s['fit_seconds']:.1f} s"
    )
    return FitResult(state, [line])


def check_state(state: dict[str, Any], checks: Checks) -> None:
    check_method_tensors(state, checks, TENSORS)


METHOD = Method(
    name=NAME,
    configure=configure,
    fit=fit_job,
    graph=GcnGraph,
    normalisation=NORMALISATION,
    check_state=check_state,
)


__all__ = ["METHOD", "GcnConfig", "GcnGraph", "GcnTrainer", "fit_gcn"]
