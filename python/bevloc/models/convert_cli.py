"""``bevloc convert --trust-pickle OLD NEW``: rewrite an old pickled checkpoint as safetensors + JSON.

Checkpoints before format version 2 were ``torch.save`` pickles, which can run arbitrary code when
loaded; bevloc now refuses them everywhere else. This command is the one place that unpickles,
and only with ``--trust-pickle``: run it on files whose origin you trust (your own training runs).
Model and training checkpoints both convert (optimiser, scheduler and RNG state are kept, so a
converted ``checkpoint.pt`` can be renamed ``checkpoint.safetensors`` and resumed).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import CheckpointError
from .checkpoint import convert_pickled


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("old", metavar="OLD", help="a pickled (format version 1) bevloc checkpoint, e.g. model.pt or RUN_DIR/checkpoint.pt")
    p.add_argument("new", metavar="NEW", help="the safetensors checkpoint to write (atomically), e.g. model.safetensors")
    p.add_argument("--trust-pickle", action="store_true",
                   help="required: confirm that OLD comes from a source you trust (unpickling it can run code)")


def run(args: argparse.Namespace) -> int:
    if not args.trust_pickle:
        raise CheckpointError(f"convert: unpickling {args.old} can run arbitrary code; pass --trust-pickle if you trust its origin")
    out = convert_pickled(args.old, args.new)
    print(f"wrote {out} ({Path(out).stat().st_size / 1e6:.1f} MB, safetensors + JSON)")
    return 0
