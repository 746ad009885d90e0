"""Read throughput of iterating a roverd trace's radar frames vs a plain sequential read of the same bytes.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_read.py [--frames 64] [--repeats 3] [--out benchmarks/RESULTS_datasets.md]

Writes an IQ1M-indoor-shaped trace (786,432 B/frame) to a temporary folder, then times (best of N, page cache
warm for every variant):
  baseline  plain ``f.readinto`` of the ``radar/iq`` file in frame-sized chunks;
  raw       ``np.array(RoverdTrace.raw_iq(i))`` for every frame (memory-mapped record, copied out);
  decoded   ``RoverdTrace.iq(i)`` (raw + IIQQ → complex64 decode);
  synced    ``Synchronizer`` iteration + ``iq(i)`` (what a pipeline does).
Also reports the peak Python-heap growth while iterating (tracemalloc): bounded ⇔ a few frames, not the trace.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np

from unrio.datasets.roverd.channels import ChannelSpec, SensorWriter
from unrio.datasets.roverd.trace import RoverdTrace
from unrio.datasets.sync import Synchronizer
from unrio.radar.config import preset
from unrio.timing import time_calls_ms


def write_trace(root: Path, n: int) -> None:
    import json

    cfg = preset("iq1m-indoor")
    c, t, r, s = cfg.iq_shape
    rng = np.random.default_rng(0)
    frame = rng.integers(-2000, 2000, size=(c, t, r, 2 * s), dtype=np.int16)
    spec = {"iq": ChannelSpec(type="i2", shape=(c, t, r, 2 * s)), "ts": ChannelSpec(type="f8"),
            "valid": ChannelSpec(type="u1")}
    with SensorWriter(root / "radar", spec) as w:
        for i in range(n):
            w.write(iq=frame, ts=1.7e9 + 0.05 * i, valid=np.uint8(1))
    (root / "radar" / "radar.json").write_text(json.dumps({"shape": [c, t, r, s],
                                                           "range_resolution": cfg.range_resolution_m,
                                                           "doppler_resolution": cfg.velocity_resolution_mps}))
    ispec = {"acc": ChannelSpec(type="f4", shape=(3,)), "avel": ChannelSpec(type="f4", shape=(3,)),
             "rot": ChannelSpec(type="f4", shape=(3,)), "ts": ChannelSpec(type="f8")}
    with SensorWriter(root / "imu", ispec) as w:
        for k in range(int(n * 5 + 20)):
            w.write(acc=np.zeros(3), avel=np.zeros(3), rot=np.zeros(3), ts=1.7e9 - 0.1 + 0.01 * k)


def best(fn, repeats: int) -> float:
    """Fastest of ``repeats`` calls (s), no warm-up: the first call's cold read counts."""
    return float(time_calls_ms(fn, repeats, warmup=0).min()) / 1e3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "trace"
        write_trace(root, a.frames)
        tr = RoverdTrace(root)
        iq_path = root / "radar" / "iq"
        fb = tr._iq.spec.frame_bytes
        nbytes = fb * tr.n_frames
        buf = bytearray(fb)

        def plain():
            with open(iq_path, "rb", buffering=0) as f:
                while f.readinto(buf) == fb:
                    pass

        def raw():
            for i in range(tr.n_frames):
                np.array(tr.raw_iq(i), copy=True)  # materialise: a bare memmap view touches no bytes

        def decoded():
            for i in range(tr.n_frames):
                tr.iq(i)

        def synced():
            for b in Synchronizer(tr):
                tr.iq(b.index)

        plain(), raw()  # warm the page cache
        times = {k: best(f, a.repeats) for k, f in
                 (("baseline", plain), ("raw", raw), ("decoded", decoded), ("synced", synced))}
        tracemalloc.start()
        decoded()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    mbps = {k: nbytes / v / 1e6 for k, v in times.items()}
    lines = [f"frames={a.frames} × {fb} B = {nbytes / 1e6:.1f} MB, best of {a.repeats}, page cache warm",
             f"{'variant':<10}{'s':>10}{'MB/s':>10}{'ratio vs baseline':>20}"]
    for k in times:
        lines.append(f"{k:<10}{times[k]:>10.4f}{mbps[k]:>10.0f}{mbps[k] / mbps['baseline']:>20.2f}")
    lines.append(f"peak Python-heap growth while iterating (decoded): {peak / 1e6:.1f} MB "
                 f"(= {peak / fb:.1f} raw frames; the trace is {nbytes / 1e6:.0f} MB)")
    text = "\n".join(lines)
    print(text)
    if a.out is not None:
        cmd = "OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_read.py " + " ".join(argv or sys.argv[1:])
        a.out.write_text(
            "# Dataset read throughput (benchmarks/bench_read.py)\n\n"
            f"Command: `{cmd.strip()}`\n\n"
            "Iterating a roverd (IQ1M-layout) trace's radar frames vs a plain sequential `readinto` of the same\n"
            "`radar/iq` bytes, same run, same warm page cache. *ratio* = throughput / baseline throughput.\n"
            "`raw` = memory-mapped record copy; `decoded` adds the IIQQ → complex64 decode; `synced` adds the\n"
            "Synchronizer's per-frame IMU/GT bundle. Machine: shared 2-core CPU (other jobs running), so\n"
            "absolute numbers are noisy; the ratio is what matters.\n\n```\n" + text + "\n```\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
