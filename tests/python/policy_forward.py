"""A flock policy file's forward pass in numpy, from the layout docs/policy-file.md documents
("The policy file"), read with the `safetensors` package (PyPI).

Reads observations (z1_m,z2_m,z3_deg,z4_deg,z5_deg,z6_deg per line) on standard input and
prints u (the network output in [-1, 1]) per line. Usage: python3 policy_forward.py FILE
"""
import sys

import numpy as np
from safetensors import safe_open


def main(path):
    with safe_open(path, framework="numpy") as f:
        meta = f.metadata()
        assert meta["format"] == "flock-policy", meta.get("format")
        sizes = [int(s) for s in meta["sizes"].split(",")]
        layers = [(f.get_tensor(f"layers.{l}.weight"), f.get_tensor(f"layers.{l}.bias")) for l in range(len(sizes) - 1)]
        scale = f.get_tensor("input_scale")
    acts = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}
    hidden, output = acts[meta["hidden_activation"]], acts[meta["output_activation"]]
    for line in sys.stdin:
        if not line.strip():
            continue
        v = [float(x) for x in line.split(",")]
        z = np.array([v[0], v[1]] + [np.deg2rad(a) for a in v[2:]], dtype=np.float32)
        x = z * scale
        for i, (w, b) in enumerate(layers):
            x = w @ x + b
            x = output(x) if i == len(layers) - 1 else hidden(x)
        print(repr(float(x[0])))


if __name__ == "__main__":
    main(sys.argv[1])
