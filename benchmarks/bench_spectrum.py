"""Spectrum front-end speed: ms per frame of IQ → cube for ``iq1m-indoor`` (64 × 3 × 4 × 256).

For each angle padding (E, A) and batch size it times, in the same run:

* ``numpy``  — the readable reference :func:`unrio.radar.spectrum.spectrum_cube`;
* ``torch``  — :class:`unrio.radar.spectrum_torch.TorchSpectrum` (``angle_method="auto"``, the DFT-matmul path);
* ``torch-fft`` — the same module with the zero-padded FFT angle path (for comparison);
* ``floor``  — a bare ``torch.fft.fftn`` over (D, E, A, R) of a preallocated complex64 tensor of the padded
  output size (B, 64, E, A, 256): the cost of one FFT the size of the cube.

Ratios printed: torch / floor (target at (4, 16): ≤ 1.5) and numpy / torch. Best of 3–7+ round-robin runs.

    .venv/bin/python benchmarks/bench_spectrum.py [--markdown benchmarks/RESULTS_spectrum.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np
import torch

from unrio.radar import spectrum as sp
from unrio.radar import spectrum_torch as tsp
from unrio.radar.config import preset

PADDINGS = ((2, 8), (4, 16), (16, 64), (64, 64))
BATCHES = (1, 16)


def time_ms(fns: dict, min_s: float = 2.0, min_reps: int = 7, max_reps: int = 60) -> dict[str, float]:
    """Best-of-N wall time (ms) of each ``fn()``, after one warm-up call each (N ≥ 3; 7 unless that
    takes longer than ``10·min_s``; more while under ``min_s``).

    The candidates run round-robin, so load from other jobs on a shared machine hits all of them alike,
    and the minimum (not the mean) is reported: it is the least noisy estimate of the intrinsic cost.
    """
    for fn in fns.values():
        fn()
    best = {k: float("inf") for k in fns}
    start, reps = time.perf_counter(), 0
    while reps < 3 or (reps < min_reps and time.perf_counter() - start < 10 * min_s) or (
            time.perf_counter() - start < min_s and reps < max_reps):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], (time.perf_counter() - t0) * 1e3)
        reps += 1
    return best


def bench_case(cfg, spec, b: int, rng, fft_path: bool) -> tuple[float, float, float, float]:
    """(numpy, torch, torch-fft, floor) ms per frame for one padding and batch size."""
    iq = (rng.standard_normal((b,) + cfg.iq_shape)
          + 1j * rng.standard_normal((b,) + cfg.iq_shape)).astype(np.complex64)
    iq_t = torch.from_numpy(iq)
    with torch.inference_mode():
        mod = tsp.TorchSpectrum(cfg, spec)
        shape = (b, cfg.chirp_loops, spec.elevation_size, spec.azimuth_size, cfg.samples_per_chirp)
        full = torch.zeros(shape, dtype=torch.complex64)
        fns = {"numpy": lambda: sp.spectrum_cube(iq, cfg, spec), "torch": lambda: mod(iq_t),
               "floor": lambda: torch.fft.fftn(full, dim=(1, 2, 3, 4))}
        if fft_path:
            mod_fft = tsp.TorchSpectrum(cfg, spec, angle_method="fft")
            fns["torch-fft"] = lambda: mod_fft(iq_t)
        t = time_ms(fns)
    t_np, t_torch, t_floor = t["numpy"] / b, t["torch"] / b, t["floor"] / b
    t_fft = t.get("torch-fft", float("nan") * b) / b
    return t_np, t_torch, t_fft, t_floor


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    ap.add_argument("--max-cube-gib", type=float, default=1.2,
                    help="skip (padding, batch) cases whose complex64 cube exceeds this (default 1.2 GiB)")
    ap.add_argument("--no-fft-path", action="store_true", help="skip the torch FFT angle path")
    ap.add_argument("--paddings", default=",".join(f"{e}x{a}" for e, a in PADDINGS),
                    help="comma-separated ExA angle paddings (default 2x8,4x16,16x64,64x64)")
    ap.add_argument("--batches", default=",".join(map(str, BATCHES)), help="comma-separated batch sizes")
    ap.add_argument("--markdown", help="also write the results section to this Markdown file")
    ap.add_argument("--append", action="store_true", help="append to --markdown instead of overwriting")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    cfg = preset("iq1m-indoor")
    rng = np.random.default_rng(0)
    rows = []
    header = ("E×A", "B", "numpy", "torch", "torch-fft", "floor", "torch/floor", "numpy/torch")
    print(f"iq1m-indoor {cfg.iq_shape}, torch {torch.__version__} ({args.threads} threads), numpy "
          f"{np.__version__}, {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    with torch.inference_mode():  # start the thread pool and allocator before the first timed case
        tsp.TorchSpectrum(cfg, sp.SpectrumConfig(elevation_size=2, azimuth_size=8))(
            torch.zeros(cfg.iq_shape, dtype=torch.complex64))
    print(("{:>7} {:>3} " + "{:>10} " * 4 + "{:>12} {:>12}").format(*header))
    paddings = [tuple(int(v) for v in p.split("x")) for p in args.paddings.split(",")]
    batches = [int(b) for b in args.batches.split(",")]
    load_before = os.getloadavg()[0]
    for n_e, n_a in paddings:
        spec = sp.SpectrumConfig(elevation_size=n_e, azimuth_size=n_a)
        for b in batches:
            cube_gib = b * cfg.chirp_loops * n_e * n_a * cfg.samples_per_chirp * 8 / 2**30
            if cube_gib > args.max_cube_gib:
                print(f"{n_e:>3}×{n_a:<3} {b:>3}  skipped: cube {cube_gib:.1f} GiB > --max-cube-gib")
                rows.append((f"{n_e}×{n_a}", b, None, None, None, None, cube_gib))
                continue
            t_np, t_torch, t_fft, t_floor = bench_case(cfg, spec, b, rng, not args.no_fft_path)
            rows.append((f"{n_e}×{n_a}", b, t_np, t_torch, t_fft, t_floor, cube_gib))
            print(f"{n_e:>3}×{n_a:<3} {b:>3} {t_np:10.2f} {t_torch:10.2f} {t_fft:10.2f} {t_floor:10.2f} "
                  f"{t_torch / t_floor:12.2f} {t_np / t_torch:12.2f}")
            sys.stdout.flush()
    load = (load_before, os.getloadavg()[0])
    print(f"1-min load average before/after: {load[0]:.1f} / {load[1]:.1f} on {os.cpu_count()} CPUs")
    if args.markdown:
        write_markdown(args, rows, load)
    return 0


def write_markdown(args, rows, load) -> None:
    cmd = f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', '')} .venv/bin/python benchmarks/bench_spectrum.py"
    cmd = " ".join([cmd] + sys.argv[1:])
    lines = [
        "" if args.append else "## Spectrum front end (`benchmarks/bench_spectrum.py`)",
        "",
        f"`{cmd}` — torch {torch.__version__} with {args.threads} thread(s), numpy {np.__version__}, "
        f"{os.cpu_count()} CPU cores shared with other jobs; 1-min load average {load[0]:.1f} → {load[1]:.1f} "
        "during the run. iq1m-indoor frames (64 × 3 × 4 × 256 complex64) → cube (64, E, A, 256); ms per frame, "
        "best of 3–7+ round-robin runs. *floor* = bare "
        "`torch.fft.fftn` over (D, E, A, R) of a preallocated complex64 tensor of the cube's padded size, "
        "measured in the same run. *torch* = `TorchSpectrum` (auto → per-Doppler DFT matmul angle step); "
        "*torch-fft* = its zero-padded FFT angle path.",
        "",
        "| E × A | batch | numpy ref | torch | torch-fft | FFT floor | torch / floor | numpy / torch |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for pad, b, t_np, t_t, t_f, t_fl, gib in rows:
        if t_np is None:
            lines.append(f"| {pad} | {b} | skipped: cube {gib:.1f} GiB | | | | | |")
        else:
            lines.append(f"| {pad} | {b} | {t_np:.2f} | {t_t:.2f} | {t_f:.2f} | {t_fl:.2f} | "
                         f"{t_t / t_fl:.2f} | {t_np / t_t:.1f} |")
    with open(args.markdown, "a" if args.append else "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print(f"wrote {args.markdown}")


if __name__ == "__main__":
    raise SystemExit(main())
