"""Export a policy (`weights/<name>/policy.safetensors` + `policy.json`) to ONNX.

    python bench/export_onnx.py weights/random_init bench/results/policy.onnx

The graph computes exactly what the node's `Mlp::act` computes: normalise
(obs - mean) / std, 4 hidden layers x @ kernel + bias with SiLU (x * sigmoid(x)), the linear
output layer, then tanh. Input `obs` [1, 45] f32, output `action` [1, 12] f32.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper
from safetensors.numpy import load_file


def build(policy_dir: Path) -> onnx.ModelProto:
    contract = json.loads((policy_dir / "policy.json").read_text())
    net = contract["network"]
    if net["activation"] != "silu" or contract["action"]["transform"] != "tanh_mean":
        raise SystemExit(f"unsupported network {net['activation']!r} / {contract['action']!r}")
    t = load_file(str(policy_dir / "policy.safetensors"))
    n_in, n_out = int(net["input_size"]), int(net["output_size"])
    inits = [
        numpy_helper.from_array(t["obs_mean"].reshape(1, n_in).astype(np.float32), "obs_mean"),
        numpy_helper.from_array(t["obs_std"].reshape(1, n_in).astype(np.float32), "obs_std"),
    ]
    nodes = [
        helper.make_node("Sub", ["obs", "obs_mean"], ["centred"]),
        helper.make_node("Div", ["centred", "obs_std"], ["x0"]),
    ]
    x = "x0"
    layers: list[str] = net["layers"]
    for i, name in enumerate(layers):
        k, b = t[f"{name}.kernel"].astype(np.float32), t[f"{name}.bias"].astype(np.float32)
        inits += [numpy_helper.from_array(k, f"{name}.kernel")]
        inits += [numpy_helper.from_array(b, f"{name}.bias")]
        nodes += [
            helper.make_node("MatMul", [x, f"{name}.kernel"], [f"{name}.mm"]),
            helper.make_node("Add", [f"{name}.mm", f"{name}.bias"], [f"{name}.pre"]),
        ]
        if i + 1 < len(layers):
            nodes += [
                helper.make_node("Sigmoid", [f"{name}.pre"], [f"{name}.sig"]),
                helper.make_node("Mul", [f"{name}.pre", f"{name}.sig"], [f"{name}.out"]),
            ]
            x = f"{name}.out"
        else:
            nodes += [helper.make_node("Tanh", [f"{name}.pre"], ["action"])]
    graph = helper.make_graph(
        nodes,
        f"{contract['name']}_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, [1, n_in])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, n_out])],
        inits,
    )
    model = helper.make_model(
        graph,
        producer_name="reemc-walk bench/export_onnx.py",
        opset_imports=[helper.make_opsetid("", 17)],
    )
    model.ir_version = 8
    onnx.checker.check_model(model)
    return model


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("policy_dir", type=Path)
    p.add_argument("out", type=Path)
    a = p.parse_args()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(build(a.policy_dir), str(a.out))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
