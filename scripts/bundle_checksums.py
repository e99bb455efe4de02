"""Add (or refresh) the `checksums` of a bundle's files in its faceret.json, for bundles exported
before `faceret-train export` wrote them (the committed models/ and tests/fixtures/ bundles,
whose checkpoints are not committed): `python scripts/bundle_checksums.py BUNDLE...`.

Only the manifest changes: every other file is hashed as it is, so run it on a bundle you
trust. Both readers then refuse a file that no longer matches (docs/bundle.md, `checksums`).
"""

from __future__ import annotations

import sys
from pathlib import Path

from faceret_train.bundle.format import MANIFEST
from faceret_train.bundle.read import bundle_members, read_manifest, sha256_of
from faceret_train.bundle.write import write_manifest
from faceret_train.core.errors import FaceretError


def add_checksums(bundle: Path) -> list[str]:
    """Write the checksums of `bundle`'s files into its manifest; returns the names hashed."""
    manifest = read_manifest(bundle)
    files = [p for p in bundle_members(bundle) if p.name != MANIFEST]
    manifest["checksums"] = {p.name: f"sha256:{sha256_of(p)}" for p in files}
    write_manifest(bundle, manifest)
    return [p.name for p in files]


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip(), file=sys.stderr)
        return 2
    for arg in argv:
        try:
            names = add_checksums(Path(arg))
        except FaceretError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print(f"{Path(arg) / MANIFEST}: checksums of {', '.join(names)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
