"""The paper configuration's hyper-parameters (`TrainConfig`), as saved in its checkpoints."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from ...core.errors import FaceretError, config_from_json
from .model import NetShape


@dataclass(frozen=True)
class TrainConfig:
    """Every hyper-parameter of a run. `paper` is the paper's configuration (§III-C)."""

    name: str = "paper"
    mesh_channels: tuple[int, ...] = (16,)
    pooled_channels: tuple[int, ...] = (64, 64)
    latent_channels: int = 16
    activation: str = "elu"
    batch_size: int = 32
    lr_generator: float = 1e-3
    lr_discriminator: float = 1e-4
    adam_betas: tuple[float, float] = (0.9, 0.999)
    discriminator_every: int = 5
    w_rec: float = 1.0
    w_cyc: float = 1.0
    w_adv: float = 0.25
    gan: str = "least-squares"
    # training + test frames per character, those that deform most; None: every frame. Keep
    # it large: without the mildly deformed frames the per-vertex mean (the standardisation's
    # zero) moves away from the neutral face and near-neutral frames become outliers
    frames: int | None = None
    test_fraction: float = 0.2
    std_floor: float = 0.01  # per-vertex std floor, relative to the mean std
    # B's networks start as copies of A's (same shapes): both latent codes begin aligned
    shared_init: bool = False
    iterations: int = 6000
    log_every: int = 25
    test_every: int = 250
    test_frames_max: int = 256
    calibration_frames: int = 1024  # per character, for the exported batch-norm statistics
    checkpoint_every: int = 500
    seed: int = 0

    @property
    def net_shape(self) -> NetShape:
        return NetShape(
            self.mesh_channels, self.pooled_channels, self.latent_channels, self.activation
        )

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> TrainConfig:
        return config_from_json(TrainConfig, d, "training configuration")


CONFIGS: dict[str, TrainConfig] = {"paper": TrainConfig()}


def get_config(name: str) -> TrainConfig:
    if name not in CONFIGS:
        raise FaceretError(f"unknown configuration '{name}' (known: {', '.join(CONFIGS)})")
    return CONFIGS[name]
