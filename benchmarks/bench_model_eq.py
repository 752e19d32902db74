"""oreos-eq speed and size: describe one scan, estimate the yaw of a pair, descriptor bytes.

Describe = the network on one normalised 64x900 range image (projection
excluded), eval mode under ``torch.inference_mode`` (batch norm folded,
channels_last). Yaw = ``estimate_yaw`` (FFT circular correlation, argmax,
parabolic refinement, confidence) of one query against 1 and 10 map
descriptors. Uses the shipped weights when present (timings do not depend on
the weight values), else a freshly initialised model.

Run: ``.venv/bin/python benchmarks/bench_model_eq.py``.
"""

from __future__ import annotations

import torch
from common import median_ms, print_table

from oreos.models.base import ModelConfig
from oreos.models.oreos_eq import OreosEq


def load_model() -> tuple[OreosEq, str]:
    try:
        from oreos.models.weights import load_default

        return load_default("oreos-eq"), "shipped weights"  # type: ignore[return-value]
    except Exception:  # noqa: BLE001 - any failure: fall back to a fresh model of the default config
        return OreosEq(ModelConfig(arch="oreos-eq", place_dim=128, orient_dim=8)).eval(), "fresh model"


def main() -> None:
    model, source = load_model()
    cfg = model.config
    g = torch.Generator().manual_seed(0)
    one = torch.rand(1, 1, cfg.rows, cfg.cols, generator=g)
    batch = torch.rand(16, 1, cfg.rows, cfg.cols, generator=g)
    rows = []
    with torch.inference_mode():
        _, w = model(batch)
        wq, wm1, wm10 = w[:1], w[1:2], w[1:11]
        wm10_16 = torch.from_numpy(OreosEq.pack_orientation(wm10))
        for threads in (1, 2):
            torch.set_num_threads(threads)
            t1 = median_ms(lambda: model(one), repeats=100, warmup=10)
            t16 = median_ms(lambda: model(batch), repeats=20, warmup=3)
            y1 = median_ms(lambda: model.estimate_yaw(wq, wm1), repeats=300, warmup=20)
            y10 = median_ms(lambda: model.estimate_yaw(wq, wm10_16), repeats=300, warmup=20)
            rows.append([threads, t1, 16 * 1000.0 / t16, y1, y10])
    print_table(
        f"oreos-eq ({source}), {cfg.rows}x{cfg.cols} input, median after warm-up",
        ["torch threads", "describe batch 1 [ms]", "batch 16 [images/s]", "yaw 1 pair [ms]",
         "yaw 1 vs 10 (fp16) [ms]"],
        rows,
    )
    sizes = model.descriptor_bytes()
    n_params = sum(p.numel() for p in model.parameters())
    print()
    print_table(
        "oreos-eq descriptor sizes",
        ["v", "w (float16)", "v + w per place", "5,000-place map (v + w)", "parameters"],
        [[f"{cfg.place_dim} float32 = {sizes['v']} B",
          f"{cfg.orient_dim} x {model.w_cols} = {sizes['w']} B",
          f"{(sizes['v'] + sizes['w']) / 1024:.1f} KiB",
          f"{5000 * (sizes['v'] + sizes['w']) / 2**20:.1f} MiB",
          f"{n_params:,}"]],
    )


if __name__ == "__main__":
    main()
