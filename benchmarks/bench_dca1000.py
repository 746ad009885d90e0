"""DCA1000 capture read throughput: memory-mapped frames (``Dca1000Trace``) vs a plain sequential read.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_dca1000.py [--frames 64] [--repeats 5] [--split-mb 16]

Writes an AWR1843 capture (mmWave SDK .cfg, 64 loops × 3 TX × 4 RX × 256 samples = 786,432 B/frame, xwr16
layout) to a temporary folder twice — as one post-processed ``adc_data.bin`` and as DCA1000-CLI split files
``adc_data_Raw_<n>.bin`` cut every ``--split-mb`` MB (not at frame boundaries) — then times, best of N with a
warm page cache, every frame of:
  baseline     plain ``f.readinto`` of the .bin in frame-sized chunks (bytes only);
  mmap-raw     ``np.array(trace.raw_words(i))`` (memory-mapped frame copied out);
  seq-decoded  ``f.readinto`` + :func:`decode_frame` (what a reader without memory maps would do);
  mmap-decoded ``trace.iq(i)`` (memory-mapped + decode to complex64 (chirp, tx, rx, sample));
  split        ``trace.iq(i)`` over the split files (frames cut by a file boundary are joined);
  valid-scan   the lost-packet zero-run scan behind ``trace.valid`` (once over the whole capture).
Prints frames/s and the ratio to the baseline, and the peak Python-heap growth while iterating (tracemalloc).
"""

from __future__ import annotations

import argparse
import tempfile
import tracemalloc
from pathlib import Path

import numpy as np

from unrio.datasets.dca1000 import Dca1000Trace, decode_frame
from unrio.timing import time_calls_ms

CFG = """\
dfeDataOutputMode 1
channelCfg 15 7 0
adcCfg 2 1
adcbufCfg -1 0 1 1 1
profileCfg 0 77 200 5.7 59 0 0 67.012 1 256 5000 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 2
chirpCfg 2 2 0 0 0 0 0 4
frameCfg 0 2 64 0 50 1 0
"""


def write_capture(root: Path, n: int, split_bytes: int | None) -> None:
    root.mkdir(parents=True, exist_ok=True)
    (root / "radar.cfg").write_text(CFG)
    rng = np.random.default_rng(0)
    frame = rng.integers(-2000, 2000, size=64 * 3 * 4 * 256 * 2, dtype=np.int16).astype("<i2").tobytes()
    if split_bytes is None:
        with (root / "adc_data.bin").open("wb") as f:
            for _ in range(n):
                f.write(frame)
        return
    data = frame * n
    for k, a in enumerate(range(0, len(data), split_bytes)):
        (root / f"adc_data_Raw_{k}.bin").write_bytes(data[a:a + split_bytes])


def best(fn, repeats: int) -> float:
    """Fastest of ``repeats`` calls (s), no warm-up: the first call's cold read counts."""
    return float(time_calls_ms(fn, repeats, warmup=0).min()) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--split-mb", type=float, default=16.0)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        one, split = Path(tmp) / "one", Path(tmp) / "split"
        write_capture(one, a.frames, None)
        write_capture(split, a.frames, int(a.split_mb * 2**20))
        tr = Dca1000Trace(one, board="awr1843boost")
        trs = Dca1000Trace(split, board="awr1843boost")
        fb = 2 * tr._fw
        n = tr.n_frames
        buf = bytearray(fb)

        def baseline():
            with (one / "adc_data.bin").open("rb", buffering=0) as f:
                for _ in range(n):
                    f.readinto(buf)

        def seq_decoded():
            with (one / "adc_data.bin").open("rb", buffering=0) as f:
                for _ in range(n):
                    f.readinto(buf)
                    decode_frame(np.frombuffer(buf, dtype="<i2"), tr.radar, tr.family, tr.iq_order)

        def mmap_raw():
            for i in range(n):
                np.array(tr.raw_words(i))

        def mmap_decoded():
            for i in range(n):
                tr.iq(i)

        def split_decoded():
            for i in range(n):
                trs.iq(i)

        def valid_scan():
            tr._valid = None
            _ = tr.valid

        for fn in (baseline, mmap_decoded):  # warm the page cache and numpy
            fn()
        times = {"baseline": best(baseline, a.repeats), "mmap-raw": best(mmap_raw, a.repeats),
                 "seq-decoded": best(seq_decoded, a.repeats), "mmap-decoded": best(mmap_decoded, a.repeats),
                 "split": best(split_decoded, a.repeats), "valid-scan": best(valid_scan, a.repeats)}
        np.testing.assert_array_equal(trs.iq(n - 1), tr.iq(n - 1))
        tracemalloc.start()
        base_mem = tracemalloc.get_traced_memory()[0]
        mmap_decoded()
        peak = tracemalloc.get_traced_memory()[1] - base_mem
        tracemalloc.stop()
    mb = n * fb / 1e6
    print(f"frames={n} × {fb} B = {mb:.1f} MB, {len(trs.bin_files)} split files, best of {a.repeats}, page cache warm")
    print(f"{'variant':<13}{'s':>8}{'frames/s':>10}{'MB/s':>9}{'ratio':>8}")
    base = times["baseline"]
    for k, t in times.items():
        print(f"{k:<13}{t:8.4f}{n / t:10.0f}{mb / t:9.0f}{base / t:8.2f}")
    print(f"peak Python-heap growth while iterating (mmap-decoded): {peak / 1e6:.1f} MB (complex64 frame = "
          f"{2 * fb / 1e6:.1f} MB; the capture is {mb:.0f} MB)")


if __name__ == "__main__":
    main()
