"""Writes the tiny ONNX models the tests run in place of real depth and pose networks.

Each has the input and output layout of the real model it stands for, and computes something
simple and known from its input, so a test can check vti's preprocessing (resizing, padding,
normalisation), the resizing of the output back to the frame, and the conversion to metres:

  metric3d.onnx                 image [1,3,616,1064] raw RGB -> pred_depth [1,1,616,1064]
                                = mean of the channels / 25.5
  depth_anything_v2.onnx        pixel_values [1,3,518,518] ImageNet-normalised
                                -> predicted_depth [1,518,518] = red in 0..1 (as "disparity")
  da3_metric.onnx               pixel_values [1,3,336,504] ImageNet-normalised
                                -> depth [1,1,336,504] = 10 x mean of the channels in 0..1
  da3_metric_dynamic.onnx       as da3_metric, any height and width, output at half resolution
  pose.onnx                     image0, image1 [1,3,H,W] -> pose [1,7]: always 0.25 m forward
                                and 10 degrees left
  pose_direction.onnx           as pose.onnx, but its translation is only a direction
  wrong_shape.onnx              a one-channel input: must be refused

Usage: python scripts/make_onnx_models.py OUT_DIR   (needs the PyPI package `onnx`)
"""

import math
import os
import sys

import onnx
from onnx import TensorProto, helper

MEAN = [0.485, 0.456, 0.406]
STD = [0.229, 0.224, 0.225]


def const(name, values, dims):
    return helper.make_tensor(name, TensorProto.FLOAT, dims, values)


def save(graph, path, metadata=None):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    model.producer_name = "vti tests"
    for key, value in (metadata or {}).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, path)


def image(name, h, w):
    return helper.make_tensor_value_info(name, TensorProto.FLOAT, [1, 3, h, w])


def unnormalise(x, out):
    """Nodes taking ImageNet-normalised `x` back to RGB in 0..1."""
    return [
        helper.make_node("Mul", [x, "std"], ["scaled"]),
        helper.make_node("Add", ["scaled", "mean"], [out]),
    ], [const("std", STD, [1, 3, 1, 1]), const("mean", MEAN, [1, 3, 1, 1])]


def metric3d(path):
    nodes = [
        helper.make_node("ReduceMean", ["image"], ["grey"], axes=[1], keepdims=1),
        helper.make_node("Mul", ["grey", "k"], ["pred_depth"]),
    ]
    graph = helper.make_graph(
        nodes, "metric3d", [image("image", 616, 1064)],
        [helper.make_tensor_value_info("pred_depth", TensorProto.FLOAT, [1, 1, 616, 1064])],
        [const("k", [1 / 25.5], [])])
    save(graph, path)


def depth_anything_v2(path):
    nodes, inits = unnormalise("pixel_values", "rgb")
    nodes += [
        helper.make_node("Slice", ["rgb", "start", "end", "axis"], ["red"]),
        helper.make_node("Reshape", ["red", "shape"], ["predicted_depth"]),
    ]
    inits += [
        helper.make_tensor("start", TensorProto.INT64, [1], [0]),
        helper.make_tensor("end", TensorProto.INT64, [1], [1]),
        helper.make_tensor("axis", TensorProto.INT64, [1], [1]),
        helper.make_tensor("shape", TensorProto.INT64, [3], [1, 518, 518]),
    ]
    graph = helper.make_graph(
        nodes, "depth_anything_v2", [image("pixel_values", 518, 518)],
        [helper.make_tensor_value_info("predicted_depth", TensorProto.FLOAT, [1, 518, 518])],
        inits)
    save(graph, path)


def da3_metric(path, dynamic):
    h, w = ("height", "width") if dynamic else (336, 504)
    nodes, inits = unnormalise("pixel_values", "rgb")
    nodes += [
        helper.make_node("ReduceMean", ["rgb"], ["grey"], axes=[1], keepdims=1),
        helper.make_node("Mul", ["grey", "k"], ["full" if dynamic else "depth"]),
    ]
    if dynamic:
        nodes.append(helper.make_node(
            "AveragePool", ["full"], ["depth"], kernel_shape=[2, 2], strides=[2, 2]))
    inits.append(const("k", [10.0], []))
    out = ["oh", "ow"] if dynamic else [336, 504]
    graph = helper.make_graph(
        nodes, "da3_metric", [image("pixel_values", h, w)],
        [helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1] + out)], inits)
    save(graph, path)


def pose(path, direction):
    # Every frame pair: 0.25 m forward (or, as a direction only, 3 units) and 10 degrees to the
    # left (about OpenCV's y axis, which points down). The output depends on the images through
    # a zero-weighted sum, so that ONNX Runtime must be given both.
    half = math.radians(-10.0) / 2
    forward = 3.0 if direction else 0.25
    motion = [0.0, 0.0, forward, 0.0, math.sin(half), 0.0, math.cos(half)]
    nodes = [
        helper.make_node("ReduceSum", ["image0"], ["s0"], keepdims=0),
        helper.make_node("ReduceSum", ["image1"], ["s1"], keepdims=0),
        helper.make_node("Add", ["s0", "s1"], ["s"]),
        helper.make_node("Mul", ["s", "zero"], ["z"]),
        helper.make_node("Add", ["motion", "z"], ["pose"]),
    ]
    graph = helper.make_graph(
        nodes, "pose", [image("image0", "height", "width"), image("image1", "height", "width")],
        [helper.make_tensor_value_info("pose", TensorProto.FLOAT, [1, 7])],
        [const("motion", motion, [1, 7]), const("zero", [0.0], [])])
    save(graph, path, {"vti:translation": "direction" if direction else "metric"})


def wrong_shape(path):
    nodes = [helper.make_node("Identity", ["image"], ["pred_depth"])]
    graph = helper.make_graph(
        nodes, "wrong_shape",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 1, 64, 64])],
        [helper.make_tensor_value_info("pred_depth", TensorProto.FLOAT, [1, 1, 64, 64])])
    save(graph, path)


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    metric3d(os.path.join(out, "metric3d.onnx"))
    depth_anything_v2(os.path.join(out, "depth_anything_v2.onnx"))
    da3_metric(os.path.join(out, "da3_metric.onnx"), dynamic=False)
    da3_metric(os.path.join(out, "da3_metric_dynamic.onnx"), dynamic=True)
    pose(os.path.join(out, "pose.onnx"), direction=False)
    pose(os.path.join(out, "pose_direction.onnx"), direction=True)
    wrong_shape(os.path.join(out, "wrong_shape.onnx"))


if __name__ == "__main__":
    main()
