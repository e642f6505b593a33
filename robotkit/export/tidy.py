"""Exact clean-ups of an exported one-step graph that onnxruntime does not do itself.

At ~0.3 µs a node, glue counts in a 30 µs graph. Each rewrite leaves every output value
bit-for-bit as it was:

- a one-step ``GRU``'s sequence output ``Y`` squeezed to ``[1, B, H]`` *is* its final state
  ``Y_h``; the next layer reads ``Y_h`` and the ``Squeeze`` goes;
- a ``Mul`` by a constant of ones and an ``Add`` of a constant of zeros go (the trainer's
  action scale and bias are 1 and 0: every robot's actions already lie in [-1, 1]), when
  the constant's shape cannot change the result's shape.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import numpy_helper


def _constants(graph: onnx.GraphProto) -> dict[str, np.ndarray]:
    values = {tensor.name: numpy_helper.to_array(tensor) for tensor in graph.initializer}
    for node in graph.node:
        if node.op_type == "Constant" and node.attribute and node.attribute[0].name == "value":
            values[node.output[0]] = numpy_helper.to_array(node.attribute[0].t)
    return values


def _consumers(graph: onnx.GraphProto, name: str) -> list[onnx.NodeProto]:
    return [node for node in graph.node if name in node.input]


def _rename_uses(graph: onnx.GraphProto, old: str, new: str) -> None:
    for node in graph.node:
        for index, name in enumerate(node.input):
            if name == old:
                node.input[index] = new


def _bypass(graph: onnx.GraphProto, node: onnx.NodeProto, kept_input: str) -> bool:
    """Remove ``node`` whose output equals ``kept_input``; False if it cannot go."""
    output = node.output[0]
    graph_outputs = {value.name for value in graph.output}
    if output not in graph_outputs:
        _rename_uses(graph, output, kept_input)
        graph.node.remove(node)
        return True
    # the output is a graph output: the producer of ``kept_input`` takes over its name
    producers = [n for n in graph.node if kept_input in n.output]
    if not producers or kept_input in graph_outputs or len(_consumers(graph, kept_input)) != 1:
        return False
    producer = producers[0]
    producer.output[list(producer.output).index(kept_input)] = output
    graph.node.remove(node)
    return True


def _fold_one_step_gru_outputs(graph: onnx.GraphProto, constants: dict[str, np.ndarray]) -> None:
    graph_outputs = {value.name for value in graph.output}
    for gru in [node for node in graph.node if node.op_type == "GRU"]:
        directions = [a.s for a in gru.attribute if a.name == "direction"]
        if directions and directions[0] not in (b"forward", b""):
            continue
        if len(gru.output) < 2 or not gru.output[1] or gru.output[0] in graph_outputs:
            continue
        if _dims(graph, gru.input[0])[:1] != [1]:
            continue  # not provably a single step
        y, y_h = gru.output[0], gru.output[1]
        users = _consumers(graph, y)
        squeezes = [
            user
            for user in users
            if user.op_type == "Squeeze"
            and len(user.input) == 2
            and user.input[1] in constants
            and constants[user.input[1]].tolist() == [1]
            and user.output[0] not in graph_outputs
        ]
        if not users or len(squeezes) != len(users):
            continue
        for squeeze in squeezes:
            _rename_uses(graph, squeeze.output[0], y_h)
            graph.node.remove(squeeze)
        gru.output[0] = ""


def _drop_identity_arithmetic(graph: onnx.GraphProto, constants: dict[str, np.ndarray]) -> None:
    for node in list(graph.node):
        if node.op_type not in ("Mul", "Add") or len(node.input) != 2:
            continue
        neutral = 1.0 if node.op_type == "Mul" else 0.0
        for position in (0, 1):
            constant, other = node.input[position], node.input[1 - position]
            value = constants.get(constant)
            # a 1-D constant broadcasts over the batch axis without growing the result
            if value is None or value.ndim > 1 or not np.all(value == neutral):
                continue
            if value.ndim == 1 and value.shape[0] != 1 and not _last_dim_is(graph, other, value):
                continue
            _bypass(graph, node, other)
            break


def _dims(graph: onnx.GraphProto, name: str) -> list[int | str]:
    """``name``'s inferred shape (symbolic dimensions as their names; [] if unknown)."""
    for info in [*graph.value_info, *graph.input, *graph.output]:
        if info.name == name:
            return [d.dim_param or d.dim_value for d in info.type.tensor_type.shape.dim]
    return []


def _last_dim_is(graph: onnx.GraphProto, name: str, value: np.ndarray) -> bool:
    """True if ``name``'s inferred last dimension equals ``value``'s length."""
    dims = _dims(graph, name)
    return bool(dims) and dims[-1] == value.shape[0]


def _drop_dead(graph: onnx.GraphProto) -> None:
    needed = {value.name for value in graph.output}
    kept: list[onnx.NodeProto] = []
    for node in reversed(list(graph.node)):
        if any(name in needed for name in node.output if name):
            kept.append(node)
            needed.update(name for name in node.input if name)
    del graph.node[:]
    graph.node.extend(reversed(kept))
    initializers = [tensor for tensor in graph.initializer if tensor.name in needed]
    del graph.initializer[:]
    graph.initializer.extend(initializers)


def tidy(model: onnx.ModelProto) -> onnx.ModelProto:
    """``model`` with the exact rewrites of the module docstring applied (in place)."""
    inferred = onnx.shape_inference.infer_shapes(model)
    graph = model.graph
    del graph.value_info[:]
    graph.value_info.extend(inferred.graph.value_info)
    constants = _constants(graph)
    _fold_one_step_gru_outputs(graph, constants)
    _drop_identity_arithmetic(graph, constants)
    _drop_dead(graph)
    del graph.value_info[:]
    return model
