"""Checks an ONNX export of NCSNv2 with the official tools (run by tests/onnx_export.rs).

usage: onnx_check.py MODEL.onnx CASE_DIR [CASE_DIR ...]

- onnx.checker.check_model(full_check=True): the model is valid ONNX at its opset, and
  shape inference goes through.
- onnxruntime (one thread) runs the model on each case's x.npy [B, 1, 6, n] and sigma.npy
  [B], and compares the score with the tch forward pass in expected.npy.

Prints one JSON object per case, {"case", "batch", "global", "elementwise"}: the maximum
|ort - tch| / max |tch| and the largest elementwise relative error among the elements with
|tch| >= 1e-3 max |tch|. Exits non-zero on any failure; the Rust test judges the errors.
"""

import json
import sys

import numpy as np
import onnx
import onnxruntime as ort


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    model_path, case_dirs = sys.argv[1], sys.argv[2:]

    model = onnx.load(model_path)
    onnx.checker.check_model(model, full_check=True)
    opsets = {o.domain: o.version for o in model.opset_import}
    if opsets.get("", None) != 17:
        print(f"opset {opsets}, expected the default domain at 17", file=sys.stderr)
        return 1
    # The batch dimension must stay symbolic, so one file serves every batch size.
    batch_dim = model.graph.input[0].type.tensor_type.shape.dim[0]
    if batch_dim.dim_param != "B":
        print(f"batch dimension {batch_dim}, expected the symbol B", file=sys.stderr)
        return 1

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(
        model_path, sess_options=options, providers=["CPUExecutionProvider"]
    )
    for case in case_dirs:
        x = np.load(f"{case}/x.npy")
        sigma = np.load(f"{case}/sigma.npy")
        expected = np.load(f"{case}/expected.npy")
        (score,) = session.run(["score"], {"x": x, "sigma": sigma})
        if score.shape != expected.shape or score.dtype != np.float32:
            print(f"{case}: output {score.shape} {score.dtype}, expected {expected.shape} float32",
                  file=sys.stderr)
            return 1
        scale = float(np.abs(expected).max())
        diff = np.abs(score.astype(np.float64) - expected.astype(np.float64))
        mask = np.abs(expected) >= 1e-3 * scale
        elementwise = float((diff[mask] / np.abs(expected[mask])).max())
        print(json.dumps({
            "case": case,
            "batch": int(x.shape[0]),
            "global": float(diff.max()) / scale,
            "elementwise": elementwise,
        }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
