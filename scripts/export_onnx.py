"""Export the shipped models to ONNX, for localizing without torch (``oreos.models.onnx_runtime``).

    .venv/bin/python scripts/export_onnx.py                     # every shipped oreos-eq and oreos model
    .venv/bin/python scripts/export_onnx.py path/to/NAME.safetensors

Writes ``NAME.onnx`` (and ``NAME.yaw.onnx`` for ``oreos``) beside each weights file and records them,
with the SHA-256 of the weights they were exported from, in ``NAME.json``; the export is checked
against torch before anything is written (``oreos.models.onnx_export``). Run it again after
``scripts/ship_weights.py`` replaced a model (that script runs it itself): an ONNX file exported from
other weights is refused at load, and the localizer falls back to torch. Needs the ``onnx`` package
(``pip install -e '.[dev]'``). For the same weights, torch and onnx versions, the output is the same bytes.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from oreos.models.onnx_export import export_onnx
from oreos.models.onnx_runtime import ONNX_ARCHS
from oreos.models.weights import default_weights_path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights", type=Path, nargs="*", help="Weights files (default: the shipped oreos-eq and oreos).")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for path in args.weights or [default_weights_path(arch) for arch in ONNX_ARCHS]:
        entry = export_onnx(path)
        files = ", ".join(f"{g['file']} ({g['bytes'] / 1e6:.2f} MB)" for g in entry["graphs"].values())
        print(f"{path}: wrote {files}, exported from {entry['exported_from_sha256'][:16]}...")


if __name__ == "__main__":
    main()
