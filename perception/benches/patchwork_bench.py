#!/usr/bin/env python3
"""Patchwork++ ground segmentation alone on the revolutions the Rust bench wrote.

Usage: patchwork_bench.py DIR REPEATS  (DIR holds rev_*.bin, float32 x, y, z, intensity)
Prints one line: `patchwork_ms median p99 max n` for the Rust bench to read.
"""
import glob
import sys
import time

import numpy as np
import pypatchworkpp

d, repeats = sys.argv[1], int(sys.argv[2])
params = pypatchworkpp.Parameters()
params.verbose = False
pw = pypatchworkpp.patchworkpp(params)
clouds = [np.fromfile(f, dtype=np.float32).reshape(-1, 4) for f in sorted(glob.glob(f"{d}/rev_*.bin"))]
times = []
for _ in range(repeats):
    for c in clouds:
        t0 = time.perf_counter()
        pw.estimateGround(c)
        times.append((time.perf_counter() - t0) * 1e3)
times.sort()
q = lambda p: times[min(len(times) - 1, int((len(times) - 1) * p))]
print(f"patchwork_ms {q(0.5):.4f} {q(0.99):.4f} {times[-1]:.4f} {len(times)}")
