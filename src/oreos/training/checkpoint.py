"""Checkpoints of a training run: model and optimizer tensors in safetensors, progress in JSON (no pickle).

A kill at any moment leaves a ``checkpoint.json`` whose tensors file exists and
matches its SHA-256 (:func:`save_checkpoint`).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import torch

from oreos.errors import WeightsError
from oreos.models.weights import load_state, read_tensors, state_tensors
from oreos.storage.atomic import FORMAT_VERSION, atomic_write_bytes, atomic_write_json
from oreos.training.run_files import CHECKPOINT_FORMAT, read_checkpoint_meta

OWN_CHECKPOINT = re.compile(r"checkpoint(-\d{8}-[0-9a-f]{12})?\.safetensors")
"""The names oreos gives a checkpoint's tensors (by step and content; ``checkpoint.safetensors`` before)."""


def save_checkpoint(run_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    state: dict[str, Any]) -> None:
    """Model + optimizer tensors in safetensors, progress in JSON.

    The tensors go to a new ``checkpoint-<step>-<sha>.safetensors`` first, then the
    JSON that names them (with their SHA-256) replaces the old one, then older
    tensor files are removed: a kill at any moment leaves a JSON whose tensors
    exist and match.
    """
    import hashlib

    from safetensors.torch import save

    tensors = {f"model.{k}": v for k, v in state_tensors(model).items()}
    opt_state = optimizer.state_dict()
    for pid, st in opt_state["state"].items():
        for name, value in st.items():
            if not isinstance(value, torch.Tensor):
                value = torch.tensor(value)
            tensors[f"opt.{pid}.{name}"] = value.detach().cpu().contiguous()
    data = save(tensors, metadata={"format": CHECKPOINT_FORMAT, "format_version": str(FORMAT_VERSION)})
    sha = hashlib.sha256(data).hexdigest()
    # named by step and content: a second checkpoint at the same step (the end of an epoch after a step's
    # checkpoint) whose tensors differ never replaces the file the current JSON names (a Ctrl-C between the two
    # writes left a JSON whose tensors did not match: test_kill, 1 run in 8)
    tensors_file = f"checkpoint-{int(state.get('global_step', 0)):08d}-{sha[:12]}.safetensors"
    meta = dict(state)
    meta.update({
        "format": CHECKPOINT_FORMAT, "format_version": FORMAT_VERSION,
        "param_groups": opt_state["param_groups"],
        "tensors_file": tensors_file,
        "tensors_sha256": sha,
    })
    atomic_write_bytes(run_dir / tensors_file, data)
    atomic_write_json(run_dir / "checkpoint.json", meta)
    for old in list(run_dir.iterdir()):  # earlier checkpoints by their exact oreos names; a user's file stays
        if old.name != tensors_file and OWN_CHECKPOINT.fullmatch(old.name) and old.is_file():
            old.unlink(missing_ok=True)


def load_checkpoint(run_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """Restore model and optimizer from ``run_dir``; returns the progress dict."""
    json_path = run_dir / "checkpoint.json"
    meta = read_checkpoint_meta(json_path)
    st_path = run_dir / meta["tensors_file"]
    tensors, _ = read_tensors(st_path, meta["tensors_sha256"])
    model_t = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    load_state(model, model_t, st_path)
    state: dict[int, dict[str, torch.Tensor]] = {}
    for k, v in tensors.items():
        if k.startswith("opt."):
            _, pid, name = k.split(".", 2)
            state.setdefault(int(pid), {})[name] = v
    param_groups = meta["param_groups"]
    try:
        optimizer.load_state_dict({"state": state, "param_groups": param_groups})
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise WeightsError(f"checkpoint {st_path}: optimizer state does not fit: {exc}") from None
    return meta
