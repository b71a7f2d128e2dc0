"""Training: configuration, the loop with exact resume, and the BEVLoc objective.

Needs torch (``pip install bevloc[train]``), except ``train.cli`` and ``train.export`` (the
``bevloc train`` / ``bevloc export`` commands: the ``bevloc`` command line imports them to build
its parser, and they import torch in ``run``), ``train.config`` and ``train.recall``. So this
package exports nothing itself; import from the modules:

* ``train.config``: ``TrainConfig``
* ``train.loop``: ``Trainer``, ``TrainResult``, ``NonFiniteLossError``
* ``train.objective``: ``BEVLocObjective``
* ``train.samples``: ``TrainSamples``, ``collate``, ``chip_geometry``
* ``train.validate``: ``ValidationConfig``, ``validate``
* ``train.recall``: coarse recall@k (numpy only)
* ``train.calibrate``: the learned registration's temperature on a validation split
* ``train.run``: ``RunConfig`` and ``train``, what ``bevloc train`` runs
"""

from __future__ import annotations

__all__: list[str] = []
