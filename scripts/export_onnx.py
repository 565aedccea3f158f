#!/usr/bin/env python3
"""Export policy bundles as ONNX controllers, for robot computers without torch.

    python scripts/export_onnx.py apc32                 # a name under policies/
    python scripts/export_onnx.py policies/apc16 runs/x/bundle
    python scripts/export_onnx.py --all                 # every policy in policies/

Writes ``controller.onnx`` and ``controller.onnx.json`` into each bundle directory
(apc_controller.deploy.onnx_export; the file contract is in apc_controller.deploy.onnx_policy) and
checks the graph against the torch modules. ``apc_node --ros-args -p backend:=onnxruntime`` runs it.
Exit code 1 and one line per bundle that does not export.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from apc_controller.deploy.onnx_export import export_onnx
from apc_controller.learning.manifest import MANIFEST_FILE, BundleError, is_estimator_only

POLICIES = Path(__file__).resolve().parents[1] / "policies"


def bundle_dir(name: str) -> Path:
    """``name`` as a directory if it is one, else ``policies/<name>``."""
    path = Path(name)
    return path if path.is_dir() else POLICIES / name


def main(argv: list[str] | None = None) -> int:
    """Export the named bundles; returns the exit code."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bundles", nargs="*", help="bundle directories or names under policies/")
    parser.add_argument(
        "--all", action="store_true", help="every bundle in policies/ but the allocation controller's estimators"
    )
    args = parser.parse_args(argv)
    paths = [bundle_dir(name) for name in args.bundles]
    if args.all:
        # An estimator-only bundle feeds the allocation controller, which the onnxruntime backend does not run.
        paths += sorted(p for p in POLICIES.iterdir() if (p / MANIFEST_FILE).is_file() and not is_estimator_only(p))
    if not paths:
        parser.error("name at least one bundle, or --all")
    failed = 0
    for path in paths:
        try:
            onnx_path = export_onnx(path)
        except BundleError as error:
            print(f"[export_onnx] {error}", file=sys.stderr)
            failed += 1
            continue
        print(f"[export_onnx] {onnx_path} ({onnx_path.stat().st_size / 1024:.0f} KiB)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
