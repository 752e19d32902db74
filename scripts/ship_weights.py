"""Ship a training run's weights as a packaged model, keeping their lineage.

    .venv/bin/python scripts/ship_weights.py RUN_WEIGHTS.safetensors --arch oreos-eq --note "why these"
    .venv/bin/python scripts/ship_weights.py RUN/best.safetensors --arch locnet --name locnet++ --note "..."

Writes ``src/oreos/weights/NAME.safetensors`` + ``.json`` (NAME: the architecture, or the method's name): the same tensors, the run's ``training_data``
(worlds, config, steps, and ``init_weights``: the chain of weights it was fine-tuned from), and a ``shipped``
entry with the source file's SHA-256 and the note; then, for oreos-eq and oreos, their ONNX export beside them
(``scripts/export_onnx.py``: the localizer runs it without torch).
"""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

from oreos.models.onnx_export import export_onnx
from oreos.models.onnx_runtime import ONNX_ARCHS
from oreos.models.weights import load_weights, read_sidecar, save_weights

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("weights", type=Path)
    ap.add_argument("--arch", required=True)
    ap.add_argument("--name", default=None, help="File name in the package (default: the architecture).")
    ap.add_argument("--note", default="")
    args = ap.parse_args()
    model = load_weights(args.weights, arch=args.arch, for_inference=False)
    info = read_sidecar(args.weights)
    source_sha = hashlib.sha256(args.weights.read_bytes()).hexdigest()
    out = ROOT / "src" / "oreos" / "weights" / (args.name or args.arch)
    st, js = save_weights(model, out, {"training": info.get("training_data"),
                                       "shipped": {"source": str(args.weights), "source_sha256": source_sha,
                                                   "note": args.note}})
    print(f"wrote {st} and {js}")
    if args.arch in ONNX_ARCHS:  # the ONNX export the localizer runs without torch (scripts/export_onnx.py)
        entry = export_onnx(st)
        print(f"wrote {', '.join(g['file'] for g in entry['graphs'].values())} (exported from {st.name})")


if __name__ == "__main__":
    main()
