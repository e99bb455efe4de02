"""Unsupervised training of the two autoencoders with a shared latent space (paper §III-C).

Per iteration (a generator step): a batch of A frames x_a and of B frames x_b (standardised),

    L_rec = |D_A(E_A(x_a)) − x_a|² + |D_B(E_B(x_b)) − x_b|²
    L_cyc = |D_A(E_B(D_B(E_A(x_a)))) − x_a|² + |D_B(E_A(D_A(E_B(x_b)))) − x_b|²
    L_adv = (C_B(D_B(E_A(x_a))) − 1)² + (C_A(D_A(E_B(x_b))) − 1)²      (least squares)
    L_G   = w_rec L_rec + w_cyc L_cyc + w_adv L_adv

and every `discriminator_every`-th iteration a discriminator step on the same batch,
L_C = ½[(C(real) − 1)² + C(fake)²] for each character, fakes detached. Adam for both.

Checkpoints hold everything a run needs to continue where it stopped (networks, optimisers, the
batch sampler's and torch's random state, the log), plain data only (faceret_train/checkpoint.py),
written atomically every `checkpoint_every` iterations and when a run is stopped: Ctrl-C or
SIGTERM ends the iteration in flight, saves and exits, so `--resume` continues from exactly that
state (bit for bit under the same thread settings: thread counts change float rounding).
Under `torchrun` each process takes `batch_size / world_size` frames and the generator and
discriminator gradients are averaged by DistributedDataParallel (gloo on CPU, NCCL on CUDA).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import Tensor, nn
from torch.nn.functional import mse_loss
from torch.nn.parallel import DistributedDataParallel
from tqdm import tqdm

from ...checkpoint import (
    CHECKPOINT_FORMAT,
    CHECKPOINT_NAME,
    CHECKPOINT_VERSION,
    CharacterState,
    save_checkpoint,
)
from ...core.atomic import make_output_folder
from ...core.errors import FaceretError
from ...data import Character, prepare_character
from ...pictures.plots import loss_curve_png
from ..base import CURVE_NAME, LOG_NAME, check_outputs_spare_inputs, plateau_iteration
from .config import TrainConfig
from .log import LOG_FIELDS, write_log_csv
from .model import (
    Retargeter,
    SparseOps,
    batch_norms,
    node_major,
    set_statistics_tracking,
)
from .runtime import Runtime, StopRequest, setup_runtime, tune_allocator
from .state import load_state

# --------------------------------------------------------------------------- modules


class _Generators(nn.Module):
    """E_A, D_A, E_B, D_B: one forward computes every generator output of a step (one
    forward per backward, as DistributedDataParallel wants)."""

    def __init__(self, net: Retargeter, ops_a: SparseOps, ops_b: SparseOps) -> None:
        super().__init__()
        self.enc_a, self.dec_a = net.enc_a, net.dec_a
        self.enc_b, self.dec_b = net.enc_b, net.dec_b
        self.ops_a, self.ops_b = ops_a, ops_b

    def forward(self, xa: Tensor, xb: Tensor) -> tuple[Tensor, ...]:
        oa, ob = self.ops_a, self.ops_b
        za, zb = self.enc_a(xa, oa), self.enc_b(xb, ob)
        rec_a, rec_b = self.dec_a(za, oa), self.dec_b(zb, ob)
        ab, ba = self.dec_b(za, ob), self.dec_a(zb, oa)
        cyc_a = self.dec_a(self.enc_b(ab, ob), oa)
        cyc_b = self.dec_b(self.enc_a(ba, oa), ob)
        return rec_a, rec_b, ab, ba, cyc_a, cyc_b


class _Discriminators(nn.Module):
    def __init__(self, net: Retargeter, ops_a: SparseOps, ops_b: SparseOps) -> None:
        super().__init__()
        self.disc_a, self.disc_b = net.disc_a, net.disc_b
        self.ops_a, self.ops_b = ops_a, ops_b

    def forward(self, real_a: Tensor, fake_a: Tensor, real_b: Tensor, fake_b: Tensor) -> Tensor:
        oa, ob = self.ops_a, self.ops_b
        la = _ls(self.disc_a(real_a, oa), 1.0) + _ls(self.disc_a(fake_a, oa), 0.0)
        lb = _ls(self.disc_b(real_b, ob), 1.0) + _ls(self.disc_b(fake_b, ob), 0.0)
        return 0.5 * (la + lb)


def _ls(p: Tensor, target: float) -> Tensor:
    return ((p - target) ** 2).mean()


# --------------------------------------------------------------------------- state


@dataclass
class TrainResult:
    out_dir: Path
    iterations: int
    log: list[dict[str, float]]
    checkpoint: Path
    summary: dict[str, Any] = field(default_factory=dict)
    # the last checkpoint as written, read back and checked (None in a torchrun process
    # other than the first, which writes none)
    state: dict[str, Any] | None = None


class Trainer:
    """One training run (one process of it, under torchrun)."""

    def __init__(
        self,
        config: TrainConfig,
        a: CharacterState,
        b: CharacterState,
        train_a: np.ndarray,
        test_a: np.ndarray,
        train_b: np.ndarray,
        test_b: np.ndarray,
        runtime: Runtime,
    ) -> None:
        if config.batch_size % runtime.world_size:
            raise FaceretError(
                f"batch size {config.batch_size} does not split over {runtime.world_size} processes"
            )
        self.config, self.rt = config, runtime
        self.a, self.b = a, b
        dev = runtime.device
        torch.manual_seed(config.seed)
        self.net = Retargeter(config.net_shape).to(dev)
        if config.shared_init:
            net = self.net
            net.enc_b.load_state_dict(net.enc_a.state_dict())
            net.dec_b.load_state_dict(net.dec_a.state_dict())
            net.disc_b.load_state_dict(net.disc_a.state_dict())
        # training never reads the running statistics (batch statistics throughout);
        # `calibrate` computes them for inference before every checkpoint
        set_statistics_tracking(self.net, False)
        self.ops_a = SparseOps(a.character.tables, dev)
        self.ops_b = SparseOps(b.character.tables, dev)

        def standardised(frames: np.ndarray, s: CharacterState) -> Tensor:
            x = (frames - s.mean[None]) / s.std[None]
            return node_major(torch.from_numpy(x.astype(np.float32))).to(dev)

        self.xa, self.xb = standardised(train_a, a), standardised(train_b, b)
        self.ta, self.tb = standardised(test_a, a), standardised(test_b, b)
        self.gens: nn.Module = _Generators(self.net, self.ops_a, self.ops_b)
        self.discs: nn.Module = _Discriminators(self.net, self.ops_a, self.ops_b)
        self._disc_raw = self.discs
        if runtime.distributed:
            ids = [dev.index] if dev.type == "cuda" else None
            self.gens = DistributedDataParallel(self.gens, device_ids=ids)
            self.discs = DistributedDataParallel(self.discs, device_ids=ids)
        c = config
        self.opt_g = torch.optim.Adam(
            self.net.generator_parameters(), lr=c.lr_generator, betas=c.adam_betas, fused=True
        )
        self.opt_d = torch.optim.Adam(
            self.net.discriminator_parameters(),
            lr=c.lr_discriminator,
            betas=c.adam_betas,
            fused=True,
        )
        self.sampler = torch.Generator(device="cpu")
        self.sampler.manual_seed(config.seed * 1_000_003 + 7919 * runtime.rank + 1)
        self.iteration = 0
        self.saved_at = -1
        self.elapsed = 0.0
        self.log: list[dict[str, float]] = []
        self._acc: dict[str, float] = {}
        self._acc_n = 0
        self._acc_d_n = 0

    # ------------------------------------------------------------------ one step

    def _batch(self, x: Tensor) -> Tensor:
        per_rank = self.config.batch_size // self.rt.world_size
        idx = torch.randint(0, x.shape[1], (per_rank,), generator=self.sampler)
        return x.index_select(1, idx.to(x.device))

    def step(self) -> dict[str, float]:
        c = self.config
        xa, xb = self._batch(self.xa), self._batch(self.xb)
        rec_a, rec_b, ab, ba, cyc_a, cyc_b = self.gens(xa, xb)
        rec = mse_loss(rec_a, xa) + mse_loss(rec_b, xb)
        cyc = mse_loss(cyc_a, xa) + mse_loss(cyc_b, xb)
        d = self._disc_raw
        for p in self.net.discriminator_parameters():
            p.requires_grad_(False)
        adv = _ls(d.disc_b(ab, self.ops_b), 1.0) + _ls(d.disc_a(ba, self.ops_a), 1.0)
        for p in self.net.discriminator_parameters():
            p.requires_grad_(True)
        loss_g = c.w_rec * rec + c.w_cyc * cyc + c.w_adv * adv
        self.opt_g.zero_grad(set_to_none=True)
        loss_g.backward()
        self.opt_g.step()
        out = {
            "loss_g": float(loss_g.detach()),
            "rec": float(rec.detach()),
            "cyc": float(cyc.detach()),
            "adv_g": float(adv.detach()),
        }
        self.iteration += 1
        if self.iteration % c.discriminator_every == 0:
            loss_d = self.discs(xa, ba.detach(), xb, ab.detach())
            self.opt_d.zero_grad(set_to_none=True)
            loss_d.backward()
            self.opt_d.step()
            out["loss_d"] = float(loss_d.detach())
        return out

    @torch.no_grad()
    def test_losses(self) -> dict[str, float]:
        """Reconstruction and cycle error (standardised MSE) on held-out frames, computed as
        the training losses are (batch statistics), nothing updated."""
        out: dict[str, float] = {}
        n = self.config.test_frames_max
        oa, ob = self.ops_a, self.ops_b
        net = self.net
        ta, tb = self.ta[:, :n], self.tb[:, :n]
        za, zb = net.enc_a(ta, oa), net.enc_b(tb, ob)
        ab, ba = net.dec_b(za, ob), net.dec_a(zb, oa)
        out["test_rec_a"] = float(mse_loss(net.dec_a(za, oa), ta))
        out["test_rec_b"] = float(mse_loss(net.dec_b(zb, ob), tb))
        out["test_cyc_a"] = float(mse_loss(net.dec_a(net.enc_b(ab, ob), oa), ta))
        out["test_cyc_b"] = float(mse_loss(net.dec_b(net.enc_a(ba, oa), ob), tb))
        return out

    @torch.no_grad()
    def calibrate(self) -> None:
        """Running batch-norm statistics for inference, on the paths the bundle runs: E_A on
        A's training frames and D_B on E_A's codes (A→B), E_B and D_A likewise (B→A). In
        training every pass normalises with its own batch, the cross passes D_B(E_A(x_a))
        included; these averages over fixed batches of training frames reproduce that in
        inference mode. Deterministic; the training itself never reads them."""
        net, c = self.net, self.config
        gens = (net.enc_a, net.enc_b, net.dec_a, net.dec_b)
        for m in gens:
            for bn in batch_norms(m):
                bn.reset_statistics(None)
            set_statistics_tracking(m, True)
        try:
            paths = (
                (self.xa, net.enc_a, net.dec_b, self.ops_a, self.ops_b),
                (self.xb, net.enc_b, net.dec_a, self.ops_b, self.ops_a),
            )
            for x, enc, dec, o_in, o_out in paths:
                n = min(int(x.shape[1]), c.calibration_frames)
                idx = torch.linspace(0, x.shape[1] - 1, n, dtype=torch.float64).round().long()
                idx = idx.to(x.device)
                for s in range(0, n, c.batch_size):
                    dec(enc(x.index_select(1, idx[s : s + c.batch_size]), o_in), o_out)
        finally:
            for m in gens:
                set_statistics_tracking(m, False)
                for bn in batch_norms(m):
                    bn.momentum = 0.1

    # ------------------------------------------------------------------ state

    def state_dict(self) -> dict[str, Any]:
        samplers: list[Any] = [self.sampler.get_state()]
        if self.rt.distributed:
            gathered: list[Any] = [None] * self.rt.world_size
            dist.all_gather_object(gathered, self.sampler.get_state())
            samplers = gathered
        return {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "config": self.config.to_json(),
            "iteration": self.iteration,
            "elapsed_s": self.elapsed,
            "world_size": self.rt.world_size,
            "net": self.net.state_dict(),
            "opt_g": self.opt_g.state_dict(),
            "opt_d": self.opt_d.state_dict(),
            "samplers": samplers,
            "torch_rng": torch.get_rng_state(),
            "log": self.log,
            "acc": (self._acc, self._acc_n, self._acc_d_n),
            "a": self.a.to_json(),
            "b": self.b.to_json(),
        }

    def load_state_dict(self, s: dict[str, Any]) -> None:
        if s["world_size"] != self.rt.world_size:
            raise FaceretError(
                f"the checkpoint was made by {s['world_size']} process(es), this run has "
                f"{self.rt.world_size}: resume with the same number"
            )
        for key in ("a", "b"):
            want = s[key]["data"]["fingerprint"]
            have = getattr(self, key).data["fingerprint"]
            if want != have:
                raise FaceretError(
                    f"--resume: character {key}'s data differ from the checkpoint's "
                    f"({have} vs {want}); same rig, landmarks and animations are needed"
                )
        try:
            self.net.load_state_dict(s["net"])
            self.opt_g.load_state_dict(s["opt_g"])
            self.opt_d.load_state_dict(s["opt_d"])
            self.sampler.set_state(s["samplers"][self.rt.rank])
            torch.set_rng_state(s["torch_rng"])
            self.iteration = int(s["iteration"])
            self.elapsed = float(s["elapsed_s"])
            self.log = [dict(row) for row in s["log"]]
            acc, n, nd = s["acc"]
            self._acc, self._acc_n, self._acc_d_n = dict(acc), int(n), int(nd)
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise FaceretError(
                f"--resume: the checkpoint does not fit this run ({first})"
            ) from None

    # ------------------------------------------------------------------ the loop

    def _accumulate(self, losses: dict[str, float]) -> None:
        for k, v in losses.items():
            self._acc[k] = self._acc.get(k, 0.0) + v
        self._acc_n += 1
        if "loss_d" in losses:
            self._acc_d_n += 1

    def _log_row(self, ms: float) -> dict[str, float]:
        row: dict[str, float] = {
            "iteration": float(self.iteration),
            "elapsed_s": self.elapsed,
            "ms_per_iteration": ms,
        }
        keys = ["loss_g", "rec", "cyc", "adv_g", "loss_d"]
        vals = [
            self._acc.get(k, math.nan) / (self._acc_d_n if k == "loss_d" else self._acc_n)
            if (self._acc_d_n if k == "loss_d" else self._acc_n)
            else math.nan
            for k in keys
        ]
        if self.rt.distributed:
            t = torch.tensor(vals, dtype=torch.float64, device=self.rt.device)  # NCCL: on GPU
            dist.all_reduce(t)
            vals = (t / self.rt.world_size).cpu().tolist()
        row.update(dict(zip(keys, vals, strict=True)))
        self._acc, self._acc_n, self._acc_d_n = {}, 0, 0
        return row

    def run(
        self,
        iterations: int,
        out_dir: Path,
        *,
        progress: bool = True,
        callback: Callable[[int], None] | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> None:
        """Train up to `iterations`, checkpointing every `checkpoint_every`. When `stop()`
        turns true (a signal, see `StopRequest`), the loop ends after the iteration in flight:
        it saves that state, whole, and raises KeyboardInterrupt. A KeyboardInterrupt raised
        inside an iteration saves nothing: the networks, optimisers and sampler would be
        caught between two steps (the batch drawn, the update half done), and resuming from
        that would not repeat the run; the last checkpoint stays."""
        c = self.config
        bar = None
        if progress and self.rt.main:
            bar = tqdm(total=iterations, initial=self.iteration, unit="it", dynamic_ncols=True)
        last_t = time.perf_counter()
        last_i = self.iteration
        try:
            while self.iteration < iterations:
                t0 = time.perf_counter()
                losses = self.step()
                self.elapsed += time.perf_counter() - t0
                self._accumulate(losses)
                i = self.iteration
                if bar is not None:
                    bar.update(1)
                if i % c.log_every == 0 or i == iterations:
                    now = time.perf_counter()
                    ms = (now - last_t) / max(i - last_i, 1) * 1e3
                    row = self._log_row(ms)
                    if i % c.test_every == 0 or i == iterations:
                        row.update(self.test_losses())
                    self.log.append(row)
                    if bar is not None:
                        bar.set_postfix(
                            g=f"{row['loss_g']:.3f}", rec=f"{row['rec']:.3f}", ms=f"{ms:.0f}"
                        )
                    last_t, last_i = time.perf_counter(), i
                if i % c.checkpoint_every == 0 or i == iterations:
                    self.save(out_dir)
                if callback is not None:
                    callback(i)
                if stop is not None and self._all_agree(stop()):
                    if self.saved_at != self.iteration:
                        self.save(out_dir)
                    raise KeyboardInterrupt
        finally:
            if bar is not None:
                bar.close()

    def _all_agree(self, flag: bool) -> bool:
        """`flag` of any process (under torchrun every process must stop at one iteration)."""
        if not self.rt.distributed:
            return flag
        t = torch.tensor([1.0 if flag else 0.0], device=self.rt.device)
        dist.all_reduce(t, op=dist.ReduceOp.MAX)
        return bool(t.item() > 0)

    def save(self, out_dir: Path) -> None:
        """Checkpoint (with inference statistics), CSV log and loss curve (rank 0),
        atomically."""
        self.calibrate()
        state = self.state_dict()  # every rank takes part (sampler states are gathered)
        self.saved_at = self.iteration
        if not self.rt.main:
            return
        save_checkpoint(out_dir / CHECKPOINT_NAME, state)
        write_log_csv(out_dir / LOG_NAME, self.log)
        if self.log:
            loss_curve_png(out_dir / CURVE_NAME, self.log, title=f"faceret · {self.config.name}")


# --------------------------------------------------------------------------- entry point


def fit(
    *,
    source: Character,
    source_anims: list[str | Path],
    target: Character,
    target_anims: list[str | Path],
    out_dir: str | Path,
    config: TrainConfig,
    device: str = "auto",
    threads: int | None = None,
    resume: bool = False,
    progress: bool = True,
    callback: Callable[[int], None] | None = None,
    checkpoint_every: int | None = None,
) -> TrainResult:
    """Train (or continue) a run into `out_dir`; returns it with its last checkpoint's state.
    `checkpoint_every` (when given) replaces the configuration's, also on resume (the interval
    changes nothing else); otherwise a resumed run keeps its own."""
    out = Path(out_dir)
    rt = setup_runtime(device, threads)
    if rt.device.type == "cpu":
        tune_allocator()
    ckpt_path = out / CHECKPOINT_NAME
    state: dict[str, Any] | None = None
    if resume and ckpt_path.exists():
        state = load_state(ckpt_path)
        try:
            saved = TrainConfig.from_json(state["config"])
        except (TypeError, ValueError) as e:
            raise FaceretError(
                f"{ckpt_path}: its training configuration is unusable ({e})"
            ) from None
        config = replace(saved, iterations=config.iterations)
    elif ckpt_path.exists():
        raise FaceretError(
            f"{ckpt_path} exists: pass --resume to continue that run, or remove it to start over"
        )
    elif resume and rt.main:
        print(f"{ckpt_path}: no checkpoint yet, starting a new run")
    if checkpoint_every is not None:
        config = replace(config, checkpoint_every=checkpoint_every)
    if config.checkpoint_every < 1:
        raise FaceretError(f"--checkpoint-every must be ≥ 1, not {config.checkpoint_every}")
    check_outputs_spare_inputs(out, [Path(p) for p in [*source_anims, *target_anims]])
    data_a = prepare_character(
        source,
        list(source_anims),
        frame_count=config.frames,
        test_fraction=config.test_fraction,
        std_floor_rel=config.std_floor,
        seed=config.seed,
    )
    data_b = prepare_character(
        target,
        list(target_anims),
        frame_count=config.frames,
        test_fraction=config.test_fraction,
        std_floor_rel=config.std_floor,
        seed=config.seed + 1,
    )
    a, b = CharacterState.of(data_a), CharacterState.of(data_b)
    trainer = Trainer(config, a, b, data_a.train, data_a.test, data_b.train, data_b.test, rt)
    if state is not None:
        trainer.load_state_dict(state)
        if rt.main:
            print(f"resuming {ckpt_path} at iteration {trainer.iteration}")
    if rt.main:
        make_output_folder(out)
        print(
            f"training '{config.name}' on {rt.device} ×{rt.world_size}: "
            f"A {source.vertex_count} vertices, {data_a.train_idx.size} train / "
            f"{data_a.test_idx.size} test frames; B {target.vertex_count} vertices, "
            f"{data_b.train_idx.size} / {data_b.test_idx.size}"
        )
    request = StopRequest()
    previous = request.install()
    try:
        trainer.run(
            config.iterations, out, progress=progress, callback=callback, stop=request.asked
        )
    finally:
        request.uninstall(previous)
    if trainer.saved_at != trainer.iteration:  # e.g. resumed at the end: fresh statistics
        trainer.save(out)
    if rt.distributed:
        _check_in_sync(trainer)
    summary = training_summary(trainer)
    final = load_state(ckpt_path) if rt.main else None
    if rt.distributed:
        dist.barrier()
    return TrainResult(out, trainer.iteration, trainer.log, ckpt_path, summary, final)


def _check_in_sync(trainer: Trainer) -> None:
    """Every process must end with the same parameters (DDP keeps them equal)."""
    flat = torch.cat([p.detach().reshape(-1).double().cpu() for p in trainer.net.parameters()])
    total = torch.tensor(
        [flat.sum().item(), (flat * flat).sum().item()],
        dtype=torch.float64,
        device=trainer.rt.device,
    )
    mine = total.clone()
    dist.broadcast(total, 0)
    if not torch.allclose(mine, total, rtol=1e-9, atol=0.0):
        raise FaceretError(f"process {trainer.rt.rank}: parameters drifted from process 0's")


def training_summary(trainer: Trainer) -> dict[str, Any]:
    log = trainer.log
    last = log[-1] if log else {}
    its = max(trainer.iteration, 1)
    return {
        "iterations_done": trainer.iteration,
        "device": str(trainer.rt.device),
        "processes": trainer.rt.world_size,
        "threads": torch.get_num_threads() if trainer.rt.device.type == "cpu" else None,
        "train_seconds": round(trainer.elapsed, 3),
        "ms_per_iteration": round(trainer.elapsed / its * 1e3, 3),
        "plateau_iteration": plateau_iteration(log),
        "final": {k: last[k] for k in LOG_FIELDS[3:] if k in last and not math.isnan(last[k])},
    }
