#!/usr/bin/env python3
"""A tiny soil-image classifier in ONNX, made here (no weights are downloaded), and
onnxruntime's answer on fixed inputs, for mapping's ONNX test.

Usage: make_soil_model.py OUTDIR
Writes OUTDIR/soil_tiny.onnx (input `image` 1x3x224x224 float, output `probs` 1x3 softmax,
like a fine-tuned GoogLeNet's head in thesis 5.3.3 but a few hundred weights: Conv 7x7/4 ->
Relu -> GlobalAveragePool -> Flatten -> Gemm -> Softmax, weights from numpy seed 5),
OUTDIR/inputs.bin (4 images, float32, NCHW) and OUTDIR/ort_probs.txt (onnxruntime's
outputs, one line per image). Classes: sand, soil, gravel.
"""
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper

out = sys.argv[1]
rng = np.random.RandomState(5)
w1 = (rng.randn(4, 3, 7, 7) * 0.1).astype(np.float32)
b1 = (rng.randn(4) * 0.1).astype(np.float32)
w2 = (rng.randn(3, 4) * 2.0).astype(np.float32)
b2 = (rng.randn(3) * 0.1).astype(np.float32)
nodes = [
    helper.make_node("Conv", ["image", "w1", "b1"], ["c1"], kernel_shape=[7, 7], strides=[4, 4], pads=[3, 3, 3, 3]),
    helper.make_node("Relu", ["c1"], ["r1"]),
    helper.make_node("GlobalAveragePool", ["r1"], ["g1"]),
    helper.make_node("Flatten", ["g1"], ["f1"], axis=1),
    helper.make_node("Gemm", ["f1", "w2", "b2"], ["logits"], transB=1),
    helper.make_node("Softmax", ["logits"], ["probs"], axis=1),
]
graph = helper.make_graph(
    nodes,
    "soil_tiny",
    [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 224, 224])],
    [helper.make_tensor_value_info("probs", TensorProto.FLOAT, [1, 3])],
    initializer=[numpy_helper.from_array(a, n) for a, n in [(w1, "w1"), (b1, "b1"), (w2, "w2"), (b2, "b2")]],
)
model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], producer_name="excavator-stack")
model.ir_version = 8
model.metadata_props.append(onnx.StringStringEntryProto(key="classes", value="sand,soil,gravel"))
onnx.checker.check_model(model)
onnx.save(model, f"{out}/soil_tiny.onnx")

imgs = rng.rand(4, 1, 3, 224, 224).astype(np.float32)
# make the images differ in brightness so the classes differ
for k in range(4):
    imgs[k] *= 0.25 + 0.5 * k
imgs.tofile(f"{out}/inputs.bin")
sess = ort.InferenceSession(f"{out}/soil_tiny.onnx", providers=["CPUExecutionProvider"])
with open(f"{out}/ort_probs.txt", "w") as f:
    for k in range(4):
        p = sess.run(["probs"], {"image": imgs[k]})[0][0]
        f.write(" ".join(f"{v:.9g}" for v in p) + "\n")
