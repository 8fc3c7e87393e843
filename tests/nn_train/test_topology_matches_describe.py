#!/usr/bin/python3
"""The PyTorch model's layer table is the C++ one: the table mtrl-describe prints and the one
read from nn/model/model.hpp agree layer by layer, and the PyTorch module has as many parameters.

usage: test_topology_matches_describe.py MTRL_DESCRIBE
"""

import json
import subprocess
import sys

import nntest

nntest.need_torch()
import model as mdl  # noqa: E402

tool = sys.argv[1] if len(sys.argv) > 1 else ""
nntest.need_tool(tool, "mtrl-describe")
doc = json.loads(subprocess.run([tool, "--json"], capture_output=True, text=True, check=True).stdout)
names = [p["name"] for p in doc["presets"]]
nntest.check({"paper", "f405"} <= set(names), "mtrl-describe lists the paper and f405 presets (%s)" % ", ".join(names))
for p in doc["presets"]:
    a = mdl.topology_from_describe_json(doc, p["name"])
    b = mdl.topology_from_header(p["name"])
    c = mdl.load_topology(p["name"])   # default route: nn/model/presets.json
    nntest.check(c.as_dict()["towers"] == a.as_dict()["towers"], "%s: default route (%s) gives the same table" % (p["name"], c.source))
    nntest.check(a.as_dict()["towers"] == b.as_dict()["towers"] and a.input_shape == b.input_shape
                 and abs(a.input_mean - b.input_mean) < 1e-6 and a.preset_id == b.preset_id,
                 "%s: describe JSON and model.hpp give the same layer table" % p["name"])
    nntest.check(a.parameters() == p["parameters"], "%s: %d parameters, as mtrl-describe says" % (p["name"], p["parameters"]))
    if p["name"] == "f405":   # the paper preset's 43 M parameters take ~1 s to allocate; counted above
        net = mdl.MTRL(a)
        n = sum(t.numel() for t in net.parameters())
        nntest.check(n == p["parameters"], "f405: the PyTorch module has %d parameters" % n)
        shapes = {k: v.shape for k, v in net.named_tensors()}
        for t in p["towers"]:
            for l in t["layers"]:
                nntest.check(tuple(shapes[l["tensors"]["weight"]]) == tuple(l["weight_shape"]),
                             "f405: %s exports as %s" % (l["tensors"]["weight"], l["weight_shape"]))
paper = mdl.topology_from_describe_json(doc, "paper")
nntest.check(paper.parameters() == 43416555, "paper preset has 43,416,555 parameters (DESIGN §6)")
print("PASS")
