#!/usr/bin/env python3
"""onnxruntime's side of `cargo bench -p traj-host --bench peers` (the forward table).

Usage: ort_forward.py MODEL.onnx NODES ROUNDS REPS [BATCH THREADS]

Times `session.run` on the exported NCSNv2 (inputs x [BATCH, 1, 6, NODES] and sigma [BATCH],
BATCH 1 unless given) with THREADS intra-op threads (1 unless given), one inter-op thread,
sequential execution and all graph optimisations: ROUNDS rounds of REPS calls after 20
warm-up calls, cycling through 16 fixed inputs (x = u + sigma z, sigma log-uniform over the
schedule and shared by the batch, as the Rust side). Prints one JSON line: the mean time per
call of every round in ms, and onnxruntime's version.
"""

import json
import sys
import time

import numpy as np
import onnxruntime as ort


def main():
    model, nodes, rounds, reps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    batch = int(sys.argv[5]) if len(sys.argv) > 5 else 1
    threads = int(sys.argv[6]) if len(sys.argv) > 6 else 1
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(3)
    inputs = []
    for _ in range(16):
        sigma = np.float32(np.exp(rng.uniform(np.log(0.01), np.log(10.0))))
        x = (rng.random((batch, 1, 6, nodes)) + sigma * rng.standard_normal((batch, 1, 6, nodes))).astype(np.float32)
        inputs.append({"x": x, "sigma": np.full(batch, sigma, dtype=np.float32)})
    for i in range(20):
        session.run(None, inputs[i % 16])
    per_round_ms = []
    for _ in range(rounds):
        start = time.perf_counter()
        for i in range(reps):
            session.run(None, inputs[i % 16])
        per_round_ms.append(1e3 * (time.perf_counter() - start) / reps)
    print(json.dumps({"onnxruntime": ort.__version__, "round_ms": per_round_ms}))


if __name__ == "__main__":
    main()
