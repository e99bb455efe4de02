"""Where things are in a checkout of the repository (defined once): the repository itself, the
built-in demo pair, the table test vectors and the ICT-FaceKit model in ../shared beside it."""

from __future__ import annotations

from pathlib import Path

# python/faceret_train/core/paths.py → the repository root
REPO_ROOT = Path(__file__).resolve().parents[3]
DEMO_DIR = REPO_ROOT / "models" / "demo"
VECTORS_DIR = REPO_ROOT / "tests" / "vectors"
DEFAULT_NPZ = REPO_ROOT.parent / "shared" / "data" / "ict-facekit" / "ict_face.npz"
