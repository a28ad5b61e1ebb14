"""Forward time of DPTracker-B and -T (torch fp32, one thread): median of N calls.

Run: .venv/bin/python tools/bench_forward.py [--repeats 20]
Prints wall-clock and process-CPU medians; the latter is less disturbed by other
load on a shared machine. T's time depends on how many gates fire, so it is given
with the reference weights' active-block count.
"""
import argparse
import statistics
import time

import torch

from dptracker_core.model import build_model


def median_ms(fn, repeats):
    for _ in range(3):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - w) * 1000)
        cpu.append((time.process_time() - c) * 1000)
    return statistics.median(wall), statistics.median(cpu)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    torch.set_num_threads(1)
    generator = torch.Generator().manual_seed(7)
    template = torch.randn(1, 3, 128, 128, generator=generator)
    search = torch.randn(1, 3, 256, 256, generator=generator)
    for variant in ("t", "b"):
        torch.manual_seed(0)
        model = build_model(variant, mine=False)
        mask = model.ce_template_mask()
        with torch.inference_mode():
            active = model(template, search, mask)["active_blocks"]
            wall, cpu = median_ms(lambda m=model, k=mask: m(template, search, ce_template_mask=k), args.repeats)
        extra = f", gated blocks run: {active}" if variant == "t" else ""
        print(f"DPTracker-{variant.upper()} forward: {wall:.1f} ms wall, {cpu:.1f} ms CPU (median of {args.repeats}){extra}")


if __name__ == "__main__":
    main()
