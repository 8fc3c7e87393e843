#!/usr/bin/python3
"""Writes a float32 model with the Python sketch of docs/nn-format.md (executed from the doc
itself, so the spec cannot drift from what the C++ reader accepts), using the topology from
nn/model/presets.json. Usage: spec_writer.py REPO_ROOT PRESET OUT_FILE"""
import json
import re
import struct
import sys

root, preset_name, out = sys.argv[1], sys.argv[2], sys.argv[3]
doc = open(root + "/docs/nn-format.md", encoding="utf-8").read()
code = re.search(r"## Writing one from Python \(sketch\)\s*```python\n(.*?)```", doc, re.S).group(1)
ns = {}
exec(code, ns)  # defines write_model(path, preset, kind, tensors)
presets = json.load(open(root + "/nn/model/presets.json"))["presets"]
p = next(x for x in presets if x["name"] == preset_name)
preset = dict(name=p["name"], id=p["id"], input_h=p["input"]["shape"][0], input_w=p["input"]["shape"][1],
              conv_channels=p["conv_channels"], dense_widths=p["dense_widths"])
tensors = []
for tower in p["towers"]:
    for layer in tower["layers"]:
        n = 1
        for d in layer["weight_shape"]:
            n *= d
        # weight[i] = small deterministic values; bias = 0.01 * channel
        w = [((i * 37) % 101 - 50) * 1e-4 for i in range(n)]
        b = [0.01 * c for c in range(layer["out_channels"])]
        tensors.append(dict(name=layer["tensors"]["weight"], dtype=0, shape=layer["weight_shape"],
                            data=struct.pack("<%df" % n, *w)))
        tensors.append(dict(name=layer["tensors"]["bias"], dtype=0, shape=[layer["out_channels"]],
                            data=struct.pack("<%df" % len(b), *b)))
ns["write_model"](out, preset, 0, tensors)
print("spec_writer: wrote", out)
