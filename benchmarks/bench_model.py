"""Inference speed of the faithful ``oreos`` model: one scan (projection excluded) and batches.

Variants: plain eval model (NCHW), conv+BN fused with channels_last (what
:func:`oreos.models.weights.load_weights` returns), and that model traced and
frozen with TorchScript. Uses the shipped weights when present (speed does not
depend on the values). Run: ``.venv/bin/python benchmarks/bench_model.py [--threads N]``.
"""

from __future__ import annotations

import argparse
import copy
import os
import time
import warnings

import torch
from common import median_ms, print_table

from oreos.errors import WeightsError
from oreos.models.base import ModelConfig
from oreos.models.oreos import OreosNet
from oreos.models.weights import load_default


def base_model() -> tuple[OreosNet, str]:
    try:
        m = load_default("oreos", for_inference=False)
        return m, "shipped weights"
    except WeightsError:
        torch.manual_seed(0)
        return OreosNet(ModelConfig(arch="oreos")).eval(), "random weights (no shipped file)"


def variants(m: OreosNet) -> dict[str, torch.nn.Module]:
    plain = copy.deepcopy(m).use_channels_last(False).eval()
    fused = m.fused_copy(channels_last=True)
    x = torch.rand(1, 1, m.config.rows, m.config.cols)
    with torch.inference_mode(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scripted = torch.jit.freeze(torch.jit.trace(m.fused_copy(channels_last=True), x, check_trace=False))
    return {"plain (NCHW, BN)": plain, "fused conv+BN, channels_last": fused, "fused + TorchScript freeze": scripted}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--repeats", type=int, default=200)
    args = ap.parse_args()
    m, source = base_model()
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        for name, net in variants(m).items():
            x1 = torch.rand(1, 1, m.config.rows, m.config.cols)
            xb = torch.rand(32, 1, m.config.rows, m.config.cols)
            with torch.inference_mode():
                ms1 = median_ms(lambda: net(x1), repeats=args.repeats, warmup=20)
                msb = median_ms(lambda: net(xb), repeats=max(5, args.repeats // 20), warmup=2)
                # the yaw network on one pair
                _, w = m(x1)
                msy = median_ms(lambda: m.estimate_yaw(w, w), repeats=args.repeats, warmup=20)
            rows.append([threads, name, ms1, 32e3 / msb, msy])
    n_params = sum(p.numel() for p in m.parameters())
    print_table(
        f"oreos model ({source}, {n_params / 1e6:.2f} M parameters), 64x900 input, median after warm-up",
        ["torch threads", "variant", "batch 1 [ms]", "batch 32 [images/s]", "yaw net, 1 pair [ms]"], rows)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()) + f"; load average (1, 5, 15 min): {load} on "
          f"{os.cpu_count()} cores (the machine is shared: medians grow with the load)")


if __name__ == "__main__":
    main()
