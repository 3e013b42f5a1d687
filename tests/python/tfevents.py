"""Reads the TensorBoard event files under a log directory with TensorBoard's own readers
and prints them as one JSON object, for the end-to-end tests (tests/tests/agent_tensorboard.rs):

    {RUN: {"scalars": {TAG: [[STEP, VALUE], ...]},      # as TensorBoard shows them
           "texts": {TAG: [[STEP, TEXT], ...]},
           "records": [[TAG, STEP], ...]}}               # every value of every event, in order

RUN is a run as `tensorboard --logdir LOGDIR` names it (the directory of its event files,
relative to LOGDIR). A NaN value is written as null.

    python3 tests/python/tfevents.py LOGDIR
"""

import json
import math
import os
import sys

from tensorboard.backend.event_processing import (
    event_accumulator,
    event_file_loader,
    event_multiplexer,
)


def number(x):
    return None if math.isnan(x) else x


def records(run_dir):
    """Every (tag, step) of the run's event files in file order, read record by record."""
    out = []
    for name in sorted(os.listdir(run_dir)):
        if "tfevents" not in name:
            continue
        loader = event_file_loader.LegacyEventFileLoader(os.path.join(run_dir, name))
        for event in loader.Load():
            for value in event.summary.value:
                out.append([value.tag, event.step])
    return out


def main(logdir):
    keep_all = {event_accumulator.SCALARS: 0, event_accumulator.TENSORS: 0}
    multiplexer = event_multiplexer.EventMultiplexer(size_guidance=keep_all)
    multiplexer.AddRunsFromDirectory(logdir)
    multiplexer.Reload()
    runs = {}
    for run, tags in multiplexer.Runs().items():
        accumulator = multiplexer.GetAccumulator(run)
        scalars = {
            tag: [[e.step, number(e.value)] for e in accumulator.Scalars(tag)]
            for tag in tags["scalars"]
        }
        texts = {
            tag: [
                [e.step, e.tensor_proto.string_val[0].decode()]
                for e in accumulator.Tensors(tag)
            ]
            for tag in tags["tensors"]
        }
        run_dir = os.path.join(logdir, run) if run != "." else logdir
        runs[run] = {"scalars": scalars, "texts": texts, "records": records(run_dir)}
    json.dump(runs, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
