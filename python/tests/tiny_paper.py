"""The paper's trainer on the demo pair, at a size that runs in seconds: one setup for the
training tests (`test_train.py`) and the checkpoint hardening tests
(`test_hardening_checkpoints.py`, whose training processes import it too)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import Character, load_character
from faceret_train.methods.paper.config import CONFIGS, TrainConfig
from faceret_train.methods.paper.trainer import fit

DEMO = REPO_ROOT / "models" / "demo"
SRC_ANIM, TGT_ANIM = DEMO / "source_anim.glb", DEMO / "target_anim.glb"

# `faceret-train fit`'s arguments for the demo pair and its takes.
DEMO_FIT_ARGS = [
    *("--source", str(DEMO / "source_rig.glb")),
    *("--source-landmarks", str(DEMO / "source_landmarks.json")),
    *("--source-anim", str(SRC_ANIM)),
    *("--target", str(DEMO / "target_rig.glb")),
    *("--target-landmarks", str(DEMO / "target_landmarks.json")),
    *("--target-anim", str(TGT_ANIM)),
]

# The paper's networks and losses with a small batch and few frames.
TINY = replace(
    CONFIGS["paper"],
    batch_size=6,
    frames=48,
    log_every=4,
    test_every=8,
    checkpoint_every=4,
    test_frames_max=16,
)


def demo_pair() -> tuple[Character, Character]:
    """The demo's source and target characters with their landmarks."""
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    return a, b


def fit_tiny(pair: tuple[Character, Character], out: Path, config: TrainConfig, **kw: Any):  # noqa: ANN201
    """A training run on the demo's takes, on the CPU with one thread (deterministic and quick
    on a shared machine); `kw` goes to `fit` (resume, callback, checkpoint_every, ...)."""
    a, b = pair
    return fit(
        source=a,
        source_anims=[SRC_ANIM],
        target=b,
        target_anims=[TGT_ANIM],
        out_dir=out,
        config=config,
        device="cpu",
        threads=1,
        progress=False,
        **kw,
    )
