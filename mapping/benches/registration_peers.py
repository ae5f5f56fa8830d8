#!/usr/bin/env python3
"""small_gicp GICP and Open3D NDT on the pairs the Rust registration bench wrote.

Usage: registration_peers.py DIR REPEATS
DIR holds pairs.txt (one line per pair: index kind) and pair_<i>_src.bin / pair_<i>_tgt.bin
(float32 x, y, z). One thread for both peers. Prints one line per pair and method:
`peer <i> <method> <median_ms> <converged 0|1> <t00 .. t33>` (transform source -> target).
"""
import sys
import time

import numpy as np

d, repeats = sys.argv[1], int(sys.argv[2])
pairs = [l.split() for l in open(f"{d}/pairs.txt") if l.strip()]
load = lambda i, w: np.fromfile(f"{d}/pair_{i}_{w}.bin", dtype=np.float32).reshape(-1, 3).astype(np.float64)

methods = []
try:
    import small_gicp

    def gicp(src, tgt):
        r = small_gicp.align(tgt, src, registration_type="GICP", num_threads=1)
        return r.T_target_source, bool(r.converged)

    methods.append(("small_gicp-GICP", gicp))
except ImportError as e:
    print(f"missing small_gicp: {e}", file=sys.stderr)
try:
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)

    def ndt(src, tgt):
        s, t = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
        s.points = o3d.utility.Vector3dVector(src)
        t.points = o3d.utility.Vector3dVector(tgt)
        r = o3d.pipelines.registration.registration_ndt(s, t)
        return np.asarray(r.transformation), r.fitness > 0.5

    methods.append(("open3d-NDT", ndt))
except ImportError as e:
    print(f"missing open3d: {e}", file=sys.stderr)

for i, _kind in pairs:
    src, tgt = load(i, "src"), load(i, "tgt")
    for name, f in methods:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            T, ok = f(src, tgt)
            times.append((time.perf_counter() - t0) * 1e3)
        times.sort()
        flat = " ".join(f"{v:.9g}" for v in np.asarray(T).reshape(-1))
        print(f"peer {i} {name} {times[len(times) // 2]:.4f} {int(ok)} {flat}")
