#!/usr/bin/python3
"""Markdown tables of a training run's RUN/history.json (docs/training.md was written with it).

  /usr/bin/python3 nn/train/report.py RUN [RUN...]
"""

import datetime
import json
import os
import sys


def table(run):
    with open(os.path.join(run, "history.json"), encoding="utf-8") as f:
        h = json.load(f)
    names = list(h["epochs"][0]["val_mae"]) if h["epochs"] else []
    tests = list(h["epochs"][0].get("tests", {})) if h["epochs"] else []
    out = ["%s: arch %s, labels %s, preset %s, %d parameters, %d training / %d validation frames, batch %d, "
           "%d thread(s), lr %g" % (run, h.get("arch", "mtrl"), h.get("label_frame", "world"), h["preset"], h["parameters"],
                                    h["train_frames"], h["val_frames"], h["batch"], h["threads"], h["lr"]), ""]
    out.append("| epoch | train loss | val loss | val MAE " + " / ".join(names) + " | " +
               " | ".join("%s loss" % t for t in tests) + " | training s (cumulative) | frames/s | epoch ended (UTC) |")
    out.append("|---:|---:|---:|---|" + "---:|" * len(tests) + "---:|---:|---|")
    out.append("| before | - | %.5f | | %s | | | |" % (h["initial_val_loss"], " | ".join("" for _ in tests)))
    out.append("| constant (median) | - | %.5f | | %s | | | |" % (h["median_predictor_val_loss"], " | ".join("" for _ in tests)))
    prev = 0.0
    for e in h["epochs"]:
        dt = e["seconds_total"] - prev
        prev = e["seconds_total"]
        when = datetime.datetime.utcfromtimestamp(e["wall_time"]).strftime("%H:%M") if "wall_time" in e else ""
        best = " **" if e["epoch"] == h.get("best_epoch") else ""
        out.append("| %d%s | %.5f | %.5f | %s | %s | %.0f | %.0f | %s |" % (
            e["epoch"], best, e["train_loss_last_pass"], e["val_loss"],
            " / ".join("%.4f" % e["val_mae"][n] for n in names),
            " | ".join("%.5f" % e["tests"][t]["loss"] for t in tests), e["seconds_total"],
            h["train_frames"] / dt if dt > 0 else 0, when))
    return "\n".join(out)


if __name__ == "__main__":
    if len(sys.argv) < 2:
        print(__doc__.strip(), file=sys.stderr)
        sys.exit(2)
    print("\n\n".join(table(r) for r in sys.argv[1:]))
